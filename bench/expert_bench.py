"""dp_native vs PyTorch on the same weights: encode and denoising-step latency per batch size.

    PYTHONPATH=training /usr/bin/python3 bench/expert_bench.py [--build build] [--modalities state,rgb,pointcloud]
        [--backbones unet[,transformer]] [--batches 1,8,32,64] [--threads 1,2] [--min-time 0.3] [--out DIR]
        [--json FILE]

For each modality it writes an expert with omnid_train's default sizes and random weights (or uses
--expert DIR), times load_expert(DIR).encode / .predict in PyTorch (float32, CPU), runs
build/bin/omnid-bench-expert on the same folder (the plugin through the server's loader, with its
GEMM peak), once per thread count in --threads (both sides get the same count), and prints one
table plus JSON. x = PyTorch median / plugin median ("min x": the same for the minimum times, which
a shared machine disturbs less). With two --backbones, each modality's expert is written once per
backbone (the U-Net and the diffusion transformer at their default sizes, 1.80 M and 1.90 M
parameters for rgb) and a last table gives transformer / U-Net per batch, from the same run.
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import torch

from omnid_train.config import DEFAULT_CAMERAS, ExpertConfig
from omnid_train.export import input_specs, load_expert, save_expert
from omnid_train.policy import DiffusionPolicy


def default_expert(modality: str, out: str, seed: int = 0, backbone: str = "unet") -> str:
    cfg = ExpertConfig(modality=modality, cameras=list(DEFAULT_CAMERAS[modality]), backbone=backbone)
    cfg.normalization = {"action": {"min": [-0.3, -0.3, 0.0, -1.0], "max": [0.3, 0.3, 0.4, 1.0]},
                         "proprio": {"min": [-0.3, -0.3, 0.0, -1.0], "max": [0.3, 0.3, 0.4, 1.0]},
                         "extra": {}}
    torch.manual_seed(seed)
    model = DiffusionPolicy(cfg)
    with torch.no_grad():
        for p in model.parameters():
            p.add_(torch.randn_like(p) * 0.02)
    save_expert(model.eval(), out, {"note": "random weights for benchmarking"})
    return out


def inputs(model, batch: int, g: torch.Generator) -> dict:
    t = model.cfg.n_obs_steps
    obs = {}
    for s in input_specs(model.cfg):
        if s["kind"] == "rgb":
            obs[s["name"]] = torch.randint(0, 256, (batch, t, s["height"], s["width"], 3), generator=g,
                                           dtype=torch.uint8)
        elif s["kind"] == "pointcloud":
            lo, hi = torch.tensor(s["bounds_min"]), torch.tensor(s["bounds_max"])
            obs[s["name"]] = lo + (hi - lo) * torch.rand(batch, t, s["num_points"], 3, generator=g)
        else:
            obs[s["name"]] = torch.rand(batch, t, s["length"], generator=g) * 0.6 - 0.3
    return obs


def timed(fn, min_time: float):
    fn()
    ms = []
    start = time.perf_counter()
    while len(ms) < 5 or (time.perf_counter() - start < min_time and len(ms) < 2000):
        t0 = time.perf_counter()
        fn()
        ms.append((time.perf_counter() - t0) * 1e3)
    ms.sort()
    return {"min": ms[0], "median": ms[len(ms) // 2]}


def torch_rows(expert_dir: str, batches, min_time: float):
    model = load_expert(expert_dir)
    g = torch.Generator().manual_seed(0)
    rows = []
    with torch.no_grad():
        for b in batches:
            obs = inputs(model, b, g)
            cond = model.encode(obs)
            x = torch.randn(b, model.cfg.horizon, model.cfg.action_dim, generator=g)
            t = torch.randint(0, model.cfg.schedule.num_train_timesteps, (b,), generator=g)
            rows.append({"batch": b, "encode_ms": timed(lambda: model.encode(obs), min_time),
                         "step_ms": timed(lambda: model.predict(x, t, cond), min_time)})
    return rows


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--build", default="build")
    ap.add_argument("--modalities", default="state,rgb,pointcloud")
    ap.add_argument("--expert", action="append", default=[], help="existing expert folder(s)")
    ap.add_argument("--backbones", default="unet", help="unet, transformer or both (unet,transformer)")
    ap.add_argument("--batches", default="1,8,32,64")
    ap.add_argument("--threads", default="1,2", help="thread counts to compare at")
    ap.add_argument("--min-time", type=float, default=0.3)
    ap.add_argument("--out", default=None, help="where to write the random experts (default: a temp dir)")
    ap.add_argument("--json", default=None, help="also write the results here")
    a = ap.parse_args()
    batches = [int(b) for b in a.batches.split(",")]
    root = a.out or tempfile.mkdtemp(prefix="omnid_expert_bench_")
    experts = list(a.expert)
    if not experts:
        experts = [default_expert(m, os.path.join(root, f"{m}_{bb}"), backbone=bb)
                   for m in a.modalities.split(",") if m for bb in a.backbones.split(",")]
    exe = os.path.join(a.build, "bin", "omnid-bench-expert")
    results = []
    for threads in [int(x) for x in a.threads.split(",")]:
        torch.set_num_threads(threads)
        for d in experts:
            native = json.loads(subprocess.run(
                [exe, "--expert", d, "--batches", a.batches, "--threads", str(threads),
                 "--min-time", str(a.min_time)], check=True, capture_output=True, text=True).stdout)
            native["threads"] = threads
            net = load_expert(d)
            native["backbone"] = net.cfg.backbone
            native["parameters"] = sum(p.numel() for p in net.noise_pred_net.parameters())
            ref = torch_rows(d, batches, a.min_time)
            for n, r in zip(native["rows"], ref):
                n["torch_encode_ms"] = r["encode_ms"]
                n["torch_step_ms"] = r["step_ms"]
                for k in ("encode", "step"):
                    n[f"{k}_speedup"] = r[f"{k}_ms"]["median"] / n[f"{k}_ms"]["median"]
                    n[f"{k}_speedup_min"] = r[f"{k}_ms"]["min"] / n[f"{k}_ms"]["min"]
            results.append(native)

    print(f"torch {torch.__version__}; plugin and torch get the same thread count; times are medians in "
          "ms; x = torch/plugin (medians, then mins); GFLOP/s from min times; peak = Eigen GEMM, same run")
    hdr = (f"{'modality':<10} {'thr':>3} {'batch':>5} | {'encode':>8} {'torch':>8} {'x':>5} {'min x':>5} | "
           f"{'step':>7} {'torch':>7} {'x':>5} {'min x':>5} | {'step GF/s':>9} {'of peak':>7} | "
           f"{'enc GF/s':>8} {'of peak':>7}")
    print(hdr)
    print("-" * len(hdr))
    for res in results:
        for r in res["rows"]:
            print(f"{res['modality'][:5] + '/' + res['backbone'][:4]:<10} {res['threads']:>3} {r['batch']:>5} | {r['encode_ms']['median']:>8.3f} "
                  f"{r['torch_encode_ms']['median']:>8.3f} {r['encode_speedup']:>5.1f} "
                  f"{r['encode_speedup_min']:>5.1f} | {r['step_ms']['median']:>7.3f} "
                  f"{r['torch_step_ms']['median']:>7.3f} {r['step_speedup']:>5.1f} {r['step_speedup_min']:>5.1f} | "
                  f"{r['step_gflops']:>9.2f} {r['step_peak_fraction']:>7.2f} | "
                  f"{r['encode_gflops']:>8.2f} {r['encode_peak_fraction']:>7.2f}")
        print(f"{'':<10} peak GEMM GFLOP/s {json.dumps(res['gemm_peak_gflops'])}; step "
              f"{res['step_mflop_per_row']:.2f} MFLOP/row, encode {res['encode_mflop_per_row']:.2f} "
              f"MFLOP/row, cond_dim {res['cond_dim']} (obs {res['obs_dim']})")
    pairs = [(u, t) for u in results for t in results if u["backbone"] == "unet" and t["backbone"] == "transformer"
             and u["modality"] == t["modality"] and u["threads"] == t["threads"]]
    if pairs:
        print("\ndenoising step, transformer / U-Net (plugin medians, then mins; torch medians), same run:")
        print(f"{'modality':<10} {'thr':>3} {'batch':>5} | {'unet ms':>8} {'dit ms':>8} {'ratio':>6} {'min':>6} | "
              f"{'torch':>6}   parameters unet / dit")
        for u, t in pairs:
            for ru, rt in zip(u["rows"], t["rows"]):
                print(f"{u['modality']:<10} {u['threads']:>3} {ru['batch']:>5} | {ru['step_ms']['median']:>8.3f} "
                      f"{rt['step_ms']['median']:>8.3f} {rt['step_ms']['median'] / ru['step_ms']['median']:>6.2f} "
                      f"{rt['step_ms']['min'] / ru['step_ms']['min']:>6.2f} | "
                      f"{rt['torch_step_ms']['median'] / ru['torch_step_ms']['median']:>6.2f}   "
                      f"{u['parameters'] / 1e6:.2f} M / {t['parameters'] / 1e6:.2f} M")
    text = json.dumps({"torch": torch.__version__, "results": results}, indent=1)
    if a.json:
        with open(a.json, "w") as f:
            f.write(text)
    print(text)


if __name__ == "__main__":
    sys.exit(main())
