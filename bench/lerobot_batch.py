"""A LeRobot DiffusionPolicy of LeRobot's default size through the torchscript plugin, imported with
the U-Net's 1-D convolutions as matrix products (import_lerobot's default) and as libtorch's own
(--native-convolutions), at batch 1 to 8: the denoising step, the encode, and the chunks per
second a batch of robots gets against one robot.

    PYTHONPATH=training /usr/bin/python3 bench/lerobot_batch.py [--batches 1,2,4,8] [--steps 10]
        [--build build] [--min-time 1.0] [--json F]

The checkpoint is a stand-in with random weights in LeRobot's files and names
(tests/python/lerobot_reference.py; nothing can be downloaded here): ResNet-18 with GroupNorm,
spatial softmax with 32 keypoints, one encoder for two 96 x 96 cameras cropped to 84, the U-Net at
512 / 1024 / 2048 with kernel 5 and FiLM scale, horizon 16, two observation steps. The arithmetic
floor of a step is its FLOPs (counted from the module's convolutions and linear layers) at this
machine's float32 GEMM peak on 2 threads (365 GFLOP/s measured by bench/gemm_peak.cc; --peak-gflops).
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))
sys.path.insert(0, os.path.join(ROOT, "training"))
sys.path.insert(0, os.path.join(ROOT, "tests", "python"))


def bench(exe, plugin, expert, batches, min_time):
    cmd = [exe, "--expert", expert, "--batches", batches, "--threads", "2", "--min-time", str(min_time),
           "--plugin", plugin, "--flops-from", "none"]
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        raise SystemExit(f"omnid-bench-expert on {expert}: {p.stderr.strip()}")
    out = p.stdout
    return {r["batch"]: r for r in json.loads(out[out.index("{"):])["rows"]}


def step_flops(unet, horizon, action_dim, cond_dim):
    """Multiply-adds x 2 of one row's denoising step: every Conv1d / ConvTranspose1d / Linear."""
    import torch
    from torch import nn

    total = [0]

    def hook(m, inp, out):
        if isinstance(m, nn.Linear):
            total[0] += 2 * m.in_features * m.out_features * (out.numel() // m.out_features)
        elif isinstance(m, (nn.Conv1d, nn.ConvTranspose1d)):
            k = m.kernel_size[0]
            cin, cout = m.in_channels, m.out_channels
            positions = (out if isinstance(m, nn.Conv1d) else inp[0]).shape[-1]
            total[0] += 2 * cin * cout * k * positions

    hs = [m.register_forward_hook(hook) for m in unet.modules()
          if isinstance(m, (nn.Linear, nn.Conv1d, nn.ConvTranspose1d))]
    with torch.no_grad():
        unet(torch.randn(1, horizon, action_dim), torch.zeros(1, dtype=torch.long), torch.randn(1, cond_dim))
    for h in hs:
        h.remove()
    return total[0]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--batches", default="1,2,4,8")
    ap.add_argument("--steps", type=int, default=10, help="denoising steps a chunk (LeRobot's DDIM default: 10)")
    ap.add_argument("--build", default=os.path.join(ROOT, "build"))
    ap.add_argument("--min-time", type=float, default=1.0)
    ap.add_argument("--peak-gflops", type=float, default=365.0, help="float32 GEMM peak, 2 threads")
    ap.add_argument("--json")
    a = ap.parse_args()
    import torch

    import lerobot_reference as lr
    from omnid_train import import_lerobot

    torch.set_num_threads(2)
    exe = os.path.join(a.build, "bin", "omnid-bench-expert")
    cfg = lr.small_config(down_dims=[512, 1024, 2048], diffusion_step_embed_dim=128, crop_shape=[84, 84],
                          spatial_softmax_num_keypoints=32, noise_scheduler_type="DDIM",
                          num_inference_steps=a.steps)
    with tempfile.TemporaryDirectory() as d:
        ck = lr.Checkpoint(cfg, ["top", "wrist"], state_dim=4, env_dim=0, action_dim=4, image_shape=(3, 96, 96),
                           modes={"VISUAL": "MEAN_STD", "STATE": "MIN_MAX", "ACTION": "MIN_MAX"})
        params = sum(p.numel() for p in ck.diffusion.parameters())
        unet = ck.diffusion.unet
        cond_dim = unet.down_modules[0][0].cond_encoder[1].in_features - cfg["diffusion_step_embed_dim"]
        flops = step_flops(unet, cfg["horizon"], 4, cond_dim)
        src = os.path.join(d, "ck")
        ck.save(src, "processor", "features")
        rows = {}
        for name, native in (("matrix products", False), ("libtorch's", True)):
            out = os.path.join(d, "native" if native else "gemm")
            import_lerobot.import_checkpoint(src, out, {}, ["eef_pos", "gripper"], gemm_convs=not native)
            rows[name] = bench(exe, os.path.join(a.build, "plugins", "libomnid_torchscript.so"), out, a.batches,
                               a.min_time)
            print(f"== {name}: done", flush=True)
    print(f"LeRobot-default DiffusionPolicy: {params / 1e6:.0f} M parameters; {a.steps} denoising steps a chunk")
    print(f"denoising step: {flops / 1e9:.2f} GFLOP a row; floor at batch B = B x that / {a.peak_gflops:g} GFLOP/s")
    print("| U-Net convolutions | batch | encode ms | step ms | step ms / row | chunks/s | x one robot's | step / floor |")
    print("|---|---|---|---|---|---|---|---|")
    report = {}
    for name, by_batch in rows.items():
        one = None
        for b in sorted(by_batch):
            r = by_batch[b]
            enc, step = r["encode_ms"]["median"], r["step_ms"]["median"]
            cps = b / ((enc + a.steps * step) / 1e3)
            one = one or cps
            floor = b * flops / (a.peak_gflops * 1e9) * 1e3
            print(f"| {name} | {b} | {enc:.1f} | {step:.1f} | {step / b:.1f} | {cps:.2f} | {cps / one:.1f}x | "
                  f"{step / floor:.1f}x |")
            report.setdefault(name, []).append({"batch": b, "encode_ms": enc, "step_ms": step, "chunks_per_s": cps})
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"parameters": params, "step_flops_per_row": flops, "rows": report}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
