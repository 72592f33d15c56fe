"""Timings behind the defaults: one denoising step at batch 1, encode at batch 1, a training step.

    python3 -m omnid_train.bench --data demos.hdf5 [--threads 2] [--modalities state,rgb,...]

Prints one JSON object; each timing is [min, median] milliseconds over the repeats (eager PyTorch,
CPU). On a machine shared with other work the minimum is the one to read.
"""
import argparse
import json
import time

import numpy as np
import torch

from .config import DEFAULT_CAMERAS
from .dataset import SequenceDataset
from .train import DEFAULT_BATCH, DEFAULT_STEPS, build_config, parse_args
from .policy import DiffusionPolicy


def timings_ms(fn, repeats: int, warmup: int = 3, clock=time.perf_counter):
    """(min, median) milliseconds of `clock`; on a shared machine the minimum is the uncontended cost."""
    for _ in range(warmup):
        fn()
    ts = []
    for _ in range(repeats):
        t = clock()
        fn()
        ts.append(clock() - t)
    return round(float(np.min(ts) * 1e3), 3), round(float(np.median(ts) * 1e3), 3)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", required=True)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--modalities", default="state,rgb,depth,pointcloud")
    ap.add_argument("--train-repeats", type=int, default=10)
    ap.add_argument("--predict-repeats", type=int, default=500)
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    out = {"threads": a.threads, "torch": torch.__version__}
    for m in a.modalities.split(","):
        targs = parse_args(["--data", a.data, "--modality", m, "--out", "-"])
        cfg = build_config(targs, a.data)
        ds = SequenceDataset(a.data, cfg)
        cfg.normalization = ds.normalization()
        cfg.extra_dims = {k: int(ds.data[k].shape[1]) for k in cfg.lowdim.extra_keys}
        torch.manual_seed(0)
        model = DiffusionPolicy(cfg)
        rng = np.random.default_rng(0)
        opt = torch.optim.AdamW(model.parameters(), lr=1e-4)
        bs = DEFAULT_BATCH[m]

        def train_step():
            obs, actions = ds.batch(rng.integers(0, len(ds), bs), rng)
            loss = model.loss(obs, actions)
            opt.zero_grad()
            loss.backward()
            opt.step()

        model.train()
        train_ms = timings_ms(train_step, a.train_repeats, warmup=2)
        # CPU seconds of one step on one thread: what a step costs whatever else the machine runs.
        # One uncontended core finishes N steps in N times this, so it bounds the 2-core time.
        torch.set_num_threads(1)
        train_cpu_ms = timings_ms(train_step, a.train_repeats, warmup=1, clock=time.process_time)
        torch.set_num_threads(a.threads)
        model.eval()
        obs1, _ = ds.batch(np.array([0]))
        x = torch.randn(1, cfg.horizon, cfg.action_dim)
        t = torch.tensor([50])
        with torch.inference_mode():
            cond = model.encode(obs1)
            torch.set_num_threads(1)
            pred_1t = timings_ms(lambda: model.predict(x, t, cond), a.predict_repeats, warmup=20)
            torch.set_num_threads(a.threads)
            enc_ms = timings_ms(lambda: model.encode(obs1), 50)
            pred_ms = timings_ms(lambda: model.predict(x, t, cond), a.predict_repeats, warmup=20)
        out[m] = {"cameras": cfg.cameras or DEFAULT_CAMERAS[m], "batch_size": bs, "cond_dim": model.cond_dim,
                  "parameters": sum(p.numel() for p in model.parameters()),
                  "train_step_ms": train_ms, "train_step_cpu_ms_1thread": train_cpu_ms,
                  "encode_b1_ms": enc_ms, "predict_b1_ms": pred_ms, "predict_b1_ms_1thread": pred_1t, "default_steps": DEFAULT_STEPS[m],
                  "default_train_min_2threads": round(DEFAULT_STEPS[m] * train_ms[0] / 60e3, 1),
                  "default_train_min_1core_bound": round(DEFAULT_STEPS[m] * train_cpu_ms[0] / 60e3, 1)}
        print(json.dumps({m: out[m]}), flush=True)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
