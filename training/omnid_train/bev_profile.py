"""Where a BEV expert's training step spends its time (issue 36).

    python3 -m omnid_train.bev_profile --data runs/data/lift.hdf5 [--expert config/models/lift_bev]
        [--batch-size 32] [--repeats 8] [--threads 2] [--json FILE]

The step is cut at its stage boundaries (crop, backbone, value conv, projection, each OFG block's
cross-attention and the rest of the block, reduction, low-dim, the denoising network and its loss,
the optimizer): each stage runs forward on detached inputs and backward from the next stage's
input gradient, so every forward and backward is timed alone, and the sum is compared with the
uncut step (`model.loss` + backward + AdamW). Prints a table and, with --json, writes it.
Timings are [min, median] ms over --repeats; on a shared machine the minimum is the one to read.
"""
import argparse
import json
import time

import numpy as np
import torch

from . import bev_kernels
from .bev import crop_views, project
from .dataset import SequenceDataset
from .export import load_expert
from .policy import DiffusionPolicy
from .train import build_config, parse_args


def _leaf(t):
    return t.detach().requires_grad_(t.is_floating_point())


class Segmented:
    """One training step of a BEV DiffusionPolicy, run stage by stage with timings."""

    def __init__(self, model: DiffusionPolicy):
        self.m = model
        self.times = {}

    def _t(self, name, fn):
        t = time.perf_counter()
        out = fn()
        self.times[name] = self.times.get(name, 0.0) + time.perf_counter() - t
        return out

    def step(self, obs, actions, generator):
        m, c = self.m, self.m.cfg
        enc = m.obs_encoder
        bv, t = c.bev, c.n_obs_steps
        self.times = {}
        stack = []  # (name, output, inputs that need their gradient)

        def imgs_cams():
            imgs, cams = [], []
            for cam in c.cameras:
                img = obs[f"{cam}_rgb"]
                b = img.shape[0]
                imgs.append(img.reshape(b * t, bv.image_height, bv.image_width, 3))
                cams.append(obs[f"{cam}_camera"].reshape(b * t, 20))
            return crop_views(torch.stack(imgs, 1), torch.stack(cams, 1), bv.crop_height, bv.crop_width,
                              True, generator)
        x, cam = self._t("crop (fwd)", imgs_cams)
        n, v = x.shape[:2]
        bev = enc.bev
        feat = self._t("backbone (fwd)", lambda: bev.backbone(x.reshape((n * v,) + x.shape[2:])))
        stack.append(("backbone", feat, []))
        f_in = _leaf(feat)
        value = self._t("value conv (fwd)", lambda: bev.value(f_in))
        stack.append(("value conv", value, [(f_in, "backbone")]))
        val_in = _leaf(value)
        val5 = val_in.reshape((n, v) + value.shape[1:])
        ref, valid = self._t("projection (fwd)",
                             lambda: project(bev.ref_points, cam, x.shape[-1], x.shape[-2]))
        q = bev.query_embed[None].expand(n, -1, -1)
        q_in_prev = None
        for i, blk in enumerate(bev.blocks):
            q_in = _leaf(q) if i > 0 else q
            cross = self._t(f"block {i} cross-attention (fwd)",
                            lambda: blk.cross(q_in, bev.query_embed, val5, ref, valid))
            deps = [(val_in, "value conv")] + ([(q_in, q_in_prev)] if i > 0 else [])
            stack.append((f"block {i} cross-attention", cross, deps))
            cr_in = _leaf(cross)

            def rest():
                y = blk.norm1(q_in + cr_in)
                return blk.norm3(y + blk.ffn(y))
            q = self._t(f"block {i} norms+ffn (fwd)", rest)
            stack.append((f"block {i} norms+ffn", q, [(cr_in, f"block {i} cross-attention")]
                          + ([(q_in, q_in_prev)] if i > 0 else [])))
            q_in_prev = f"block {i} norms+ffn"
        q_last = _leaf(q)
        bevmap = q_last.transpose(1, 2).reshape(n, -1, bv.ny, bv.nx)
        bfeat = self._t("reduce+fc (fwd)", lambda: bev.fc(bev.reduce(bevmap).flatten(1)))
        stack.append(("reduce+fc", bfeat, [(q_last, q_in_prev)]))
        bf_in = _leaf(bfeat)

        def lowdim_and_cond():
            parts = []
            for key, scale, offset in enc._lowdim_norm:
                xx = obs[key].to(torch.float32)
                parts.append(xx * scale + offset)
            low = enc.lowdim(torch.cat(parts, dim=-1).reshape(n, -1))
            return torch.cat([bf_in, low], dim=-1).reshape(n // t, t * enc.step_dim)
        cond = self._t("low-dim + concat (fwd)", lowdim_and_cond)
        stack.append(("low-dim + concat", cond, [(bf_in, "reduce+fc")]))
        cond_in = _leaf(cond)
        loss = self._t("denoiser + loss (fwd)", lambda: m.loss(obs, actions, generator, cond=cond_in))
        # Backward, last stage first; each stage's input gradients feed the stage that made them.
        grads = {}
        self._t("denoiser + loss (bwd)", lambda: loss.backward())
        grads.setdefault("low-dim + concat", []).append(cond_in.grad)
        for name, out, deps in reversed(stack):
            gs = grads.pop(name, [])
            if not gs:
                continue
            if not out.requires_grad:  # a frozen backbone
                continue
            g = sum(gs[1:], gs[0])
            for leaf, _ in deps:
                leaf.grad = None
            self._t(f"{name} (bwd)", lambda: out.backward(g))
            for leaf, src in deps:
                if leaf.grad is not None and src is not None:
                    grads.setdefault(src, []).append(leaf.grad)
        return loss


def model_and_data(a):
    if a.expert:
        model = load_expert(a.expert)
        ds = SequenceDataset(a.data, model.cfg)
    else:
        targs = parse_args(["--data", a.data, "--modality", "bev", "--out", "-"])
        cfg = build_config(targs, a.data)
        ds = SequenceDataset(a.data, cfg)
        cfg.normalization = ds.normalization()
        torch.manual_seed(0)
        model = DiffusionPolicy(cfg)
    return model, ds


def profile(a) -> dict:
    torch.set_num_threads(a.threads)
    if a.reference_sampling:
        bev_kernels.disable()
    model, ds = model_and_data(a)
    model.train()
    if a.freeze_backbone:
        model.obs_encoder.bev.backbone.requires_grad_(False)
    opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=1e-5)
    rng = np.random.default_rng(0)
    gen = torch.Generator().manual_seed(0)
    batches = [ds.batch(rng.integers(0, len(ds), a.batch_size), rng) for _ in range(a.repeats + 2)]

    def full(i):
        obs, act = batches[i]
        loss = model.loss(obs, act, gen)
        opt.zero_grad()
        loss.backward()
        opt.step()

    seg = Segmented(model)
    per_stage, full_ms = {}, []
    for i in range(a.repeats + 2):
        t0 = time.perf_counter()
        full(i)
        full_ms.append((time.perf_counter() - t0) * 1e3)
        opt.zero_grad()
        obs, act = batches[i]
        seg.step(obs, act, gen)
        t0 = time.perf_counter()
        opt.step()
        seg.times["optimizer (AdamW)"] = time.perf_counter() - t0
        if i >= 2:
            for k, s in seg.times.items():
                per_stage.setdefault(k, []).append(s * 1e3)
    full_ms = full_ms[2:]
    rows = [{"stage": k, "min_ms": round(min(v), 2), "median_ms": round(float(np.median(v)), 2)}
            for k, v in per_stage.items()]
    total_min = sum(r["min_ms"] for r in rows)
    for r in rows:
        r["share"] = round(r["min_ms"] / total_min, 3)
    step = (round(min(full_ms), 1), round(float(np.median(full_ms)), 1))
    return {"batch_size": a.batch_size, "threads": a.threads, "torch": torch.__version__,
            "sampling": "fused kernel" if bev_kernels.available() else "grid_sample",
            "freeze_backbone": a.freeze_backbone,
            "expert": a.expert, "stages": rows, "stages_sum_min_ms": round(total_min, 1),
            "step_ms": step, "windows_per_s": round(a.batch_size / (step[0] / 1e3), 1)}


def main(argv=None):
    ap = argparse.ArgumentParser(prog="omnid_train.bev_profile", description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--expert", default=None, help="a BEV expert folder (its sizes and weights); "
                                                   "default: a new one at the bev defaults")
    ap.add_argument("--batch-size", type=int, default=32)
    ap.add_argument("--repeats", type=int, default=8)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--reference-sampling", action="store_true",
                    help="grid_sample instead of the fused kernel (the cost before issue 36)")
    ap.add_argument("--freeze-backbone", action="store_true", help="as omnid_train --freeze-backbone")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    out = profile(a)
    print(f"BEV training step, batch {out['batch_size']}, {out['threads']} threads (torch {out['torch']}), "
          f"sampling: {out['sampling']}, backbone {'frozen' if out['freeze_backbone'] else 'trained'}")
    print(f"{'stage':40s} {'min ms':>9s} {'median':>9s} {'share':>6s}")
    for r in out["stages"]:
        print(f"{r['stage']:40s} {r['min_ms']:9.2f} {r['median_ms']:9.2f} {100 * r['share']:5.1f}%")
    print(f"{'sum of stages (min)':40s} {out['stages_sum_min_ms']:9.1f}")
    print(f"uncut step: min {out['step_ms'][0]} ms, median {out['step_ms'][1]} ms; "
          f"{out['windows_per_s']} windows/s")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(out, f, indent=1)
    return out


if __name__ == "__main__":
    main()
