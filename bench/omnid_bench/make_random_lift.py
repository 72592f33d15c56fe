"""Random-weight stand-ins for the trained lift experts, at omnid_train's default sizes.

    PYTHONPATH=training /usr/bin/python3 bench/omnid_bench/make_random_lift.py --out DIR

writes DIR/models/{lift_state,lift_pc,lift_rgb} (the modalities and cameras of python3 -m omnid_train.pipeline:
state; pointcloud from front,side; rgb from front,wrist) and DIR/server.yaml serving the policies
of bench/omnid_bench/configs/lift/policies (lift1, lift2, lift3). The network sizes -- and so the
cost -- are those of the trained experts; only the weights are random. Use it while the trained
experts are not yet in config/models/.
"""
import argparse
import os

import torch

from omnid_train.config import ExpertConfig
from omnid_train.export import save_expert
from omnid_train.policy import DiffusionPolicy

EXPERTS = [("lift_state", "state", []), ("lift_pc", "pointcloud", ["front", "side"]),
           ("lift_rgb", "rgb", ["front", "wrist"])]
HERE = os.path.dirname(os.path.abspath(__file__))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", required=True)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    out = os.path.abspath(args.out)
    for i, (name, modality, cams) in enumerate(EXPERTS):
        cfg = ExpertConfig(modality=modality, cameras=list(cams))
        cfg.normalization = {"action": {"min": [-0.3, -0.3, 0.0, -1.0], "max": [0.3, 0.3, 0.4, 1.0]},
                             "proprio": {"min": [-0.3, -0.3, 0.0, 0.0], "max": [0.3, 0.3, 0.4, 0.08]},
                             "extra": {}}
        torch.manual_seed(args.seed + i)
        save_expert(DiffusionPolicy(cfg).eval(), os.path.join(out, "models", name),
                    training={"note": "random weights (bench/omnid_bench/make_random_lift.py)"})
    pol = os.path.join(HERE, "configs", "lift", "policies")
    with open(os.path.join(out, "server.yaml"), "w") as f:
        f.write("listen: 127.0.0.1:0\nmetrics_listen: 127.0.0.1:0\nplugin_dirs: []\n"
                "model_repository: models\n"
                "policies: [%s]\n" % ", ".join(os.path.join(pol, p) for p in ("lift1.yaml", "lift2.yaml", "lift3.yaml")) +
                "batching: {enabled: true, max_batch: 64, max_delay_us: 200}\n"
                "threads: {preprocess: 2}\nlimits: {max_inflight: 256}\n")
    print(os.path.join(out, "server.yaml"))


if __name__ == "__main__":
    main()
