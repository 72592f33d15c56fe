"""Timings behind the defaults: one denoising step at batch 1, encode at batch 1, a training step.

    python3 -m omnid_train.bench --data demos.hdf5 [--threads 2] [--modalities state,rgb,...]

Prints one JSON object. Each number is the median over the repeats (eager PyTorch, CPU).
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


def median_ms(fn, repeats: int, warmup: int = 3) -> float:
    for _ in range(warmup):
        fn()
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return float(np.median(ts) * 1e3)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", required=True)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--modalities", default="state,rgb,depth,pointcloud")
    ap.add_argument("--train-repeats", type=int, default=10)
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
        train_ms = median_ms(train_step, a.train_repeats, warmup=2)
        model.eval()
        obs1, _ = ds.batch(np.array([0]))
        x = torch.randn(1, cfg.horizon, cfg.action_dim)
        t = torch.tensor([50])
        with torch.inference_mode():
            cond = model.encode(obs1)
            enc_ms = median_ms(lambda: model.encode(obs1), 50)
            pred_ms = median_ms(lambda: model.predict(x, t, cond), 200, warmup=20)
        out[m] = {"cameras": cfg.cameras or DEFAULT_CAMERAS[m], "batch_size": bs, "cond_dim": model.cond_dim,
                  "parameters": sum(p.numel() for p in model.parameters()),
                  "train_step_ms": round(train_ms, 1), "encode_b1_ms": round(enc_ms, 2),
                  "predict_b1_ms": round(pred_ms, 3), "default_steps": DEFAULT_STEPS[m],
                  "default_train_min": round(DEFAULT_STEPS[m] * train_ms / 60e3, 1)}
        print(json.dumps({m: out[m]}), flush=True)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
