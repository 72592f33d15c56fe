"""Exports an omnid_train expert folder as a `torchscript` expert folder (docs/torchscript.md).

    python3 -m omnid_train.export_torchscript EXPERT_DIR OUT_DIR [--device cpu] [--threads N]

OUT_DIR gets model.pt, a TorchScript module with the two methods the plugin calls,

    encode(obs: Dict[str, Tensor]) -> Tensor          # [B, cond_dim]
    predict(x: Tensor, t: Tensor, cond: Tensor) -> Tensor
    encode_frame(obs: Dict[str, Tensor]) -> Tensor    # one step: [B, frame_dim]
    combine_frames(frames: Tensor) -> Tensor          # [B, n_obs_steps, frame_dim] -> [B, cond_dim]

and an expert.yaml that declares the same inputs, schedule, family and action normalization as
the source (input normalization is inside the module). The module is traced and frozen, then
checked against the eager model at other batch sizes than the one traced; an export that disagrees
is refused.
"""
import argparse
import os
import sys
import warnings
from typing import Dict, Optional

import torch
import torch.nn.functional as F
import yaml
from torch import nn

from .export import expert_dict, load_expert
from .fixtures import reference_inputs

FORMAT = "omnid-torchscript/1"
MODULE = "model.pt"


class ExportedExpert(nn.Module):
    """The plugin's methods over an eager omnid_train expert (DiffusionPolicy's encode / predict /
    predict_level). Its encoder works per frame (each step's features, concatenated step-major),
    so encode_frame is encode of one step and combine_frames the concatenation."""

    def __init__(self, model: nn.Module, family: str):
        super().__init__()
        self.model = model
        self.family = family
        self.n_obs_steps = model.cfg.n_obs_steps
        self.frame_dim = model.cond_dim // model.cfg.n_obs_steps

    def encode(self, obs: Dict[str, torch.Tensor]) -> torch.Tensor:
        return self.model.encode(obs)

    def encode_frame(self, obs: Dict[str, torch.Tensor]) -> torch.Tensor:
        cfg = self.model.cfg
        steps, cfg.n_obs_steps = cfg.n_obs_steps, 1  # the encoder reads its step count from cfg
        try:
            return self.model.encode(obs)
        finally:
            cfg.n_obs_steps = steps

    def combine_frames(self, frames: torch.Tensor) -> torch.Tensor:
        return frames.reshape(frames.shape[0], -1)

    def predict(self, x: torch.Tensor, t: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        if self.family == "ddpm":
            return self.model.predict(x, t, cond)
        return self.model.predict_level(x, t, cond)


class GemmConv1d(nn.Module):
    """nn.Conv1d (one group, no dilation, zero padding) as one matrix product over the unfolded
    input, [B * L_out, k * C_in] x [k * C_in, C_out]. libtorch 1.13's oneDNN convolution runs
    LeRobot's default U-Net (512 / 1024 / 2048 channels over 16, 8 and 4 steps) 3.5x slower at
    every batch above 1 than at batch 1, so that batching robots cost more than serving them one
    by one; as a product the step costs the same at batch 1 and little more up to batch 8
    (docs/lerobot.md, "Batching a LeRobot-size policy")."""

    def __init__(self, conv: nn.Conv1d):
        super().__init__()
        self.k, self.stride, self.pad = int(conv.kernel_size[0]), int(conv.stride[0]), int(conv.padding[0])
        w = conv.weight.detach()  # [out, in, k] -> [k * in, out], rows ordered (tap, channel)
        self.weight = nn.Parameter(w.permute(0, 2, 1).reshape(w.shape[0], -1).t().contiguous())
        bias = conv.bias.detach() if conv.bias is not None else torch.zeros(w.shape[0])
        self.bias = nn.Parameter(bias.clone())

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # [B, C_in, L] -> [B, C_out, L_out]
        b, c = x.shape[0], x.shape[1]
        cols = F.pad(x, (self.pad, self.pad)).unfold(2, self.k, self.stride)  # [B, C_in, L_out, k]
        lo = cols.shape[2]
        y = torch.addmm(self.bias, cols.permute(0, 2, 3, 1).reshape(b * lo, self.k * c), self.weight)
        return y.reshape(b, lo, -1).permute(0, 2, 1)


def gemm_convolutions(module: nn.Module) -> int:
    """Replaces every nn.Conv1d of `module` that GemmConv1d can compute (one group, no dilation,
    zero padding) by one, in place; returns how many."""
    n = 0
    for name, child in module.named_children():
        if (type(child) is nn.Conv1d and child.groups == 1 and child.dilation[0] == 1
                and child.padding_mode == "zeros" and isinstance(child.padding, tuple)):
            setattr(module, name, GemmConv1d(child))
            n += 1
        else:
            n += gemm_convolutions(child)
    return n


def example_levels(family: str, batch: int, num_train_timesteps: int, g: torch.Generator) -> torch.Tensor:
    if family == "ddpm":
        return torch.randint(0, num_train_timesteps, (batch,), generator=g)
    if family == "flow":
        return torch.rand(batch, generator=g)
    return torch.exp(torch.empty(batch).uniform_(-3.0, 4.0, generator=g))


def first_step(obs: Dict[str, torch.Tensor], s: int) -> Dict[str, torch.Tensor]:
    return {k: v[:, s:s + 1].contiguous() for k, v in obs.items()}


def trace(wrapper: nn.Module, make_obs, cond_dim: int, horizon: int, action_dim: int, family: str,
          num_train_timesteps: int, seed: int = 0, check_batches=(1, 3)) -> torch.jit.ScriptModule:
    """Traces wrapper's encode and predict (and encode_frame / combine_frames, where the wrapper
    has a frame_dim) at batch 2 and freezes the result, then checks it against the eager module at
    `check_batches` (max abs difference 1e-5), and the frames combined against encode; raises on
    a mismatch."""
    g = torch.Generator().manual_seed(seed)

    def example(b):
        return (make_obs(b), torch.randn(b, horizon, action_dim, generator=g),
                example_levels(family, b, num_train_timesteps, g), torch.randn(b, cond_dim, generator=g))

    obs, x, t, cond = example(2)
    frames = getattr(wrapper, "frame_dim", 0) > 0
    methods = {"encode": (obs,), "predict": (x, t, cond)}
    if frames:
        frame = first_step(obs, 0)
        methods["encode_frame"] = (frame,)
        methods["combine_frames"] = (torch.stack([wrapper.encode_frame(first_step(obs, s))
                                                  for s in range(wrapper.n_obs_steps)], 1),)
    with torch.no_grad(), warnings.catch_warnings():
        # Shape checks and constant crops become constants of the trace; the check below is what
        # says whether the traced module generalizes.
        warnings.simplefilter("ignore", torch.jit.TracerWarning)
        traced = torch.jit.trace_module(wrapper, methods, check_trace=False)
        # Freezing inlines the weights and folds what it can (about 20 % off a batch-1 step).
        traced = torch.jit.freeze(traced.eval(), preserved_attrs=list(methods))
        for b in check_batches:
            obs, x, t, cond = example(b)
            checks = [("encode", traced.encode(obs), wrapper.encode(obs)),
                      ("predict", traced.predict(x, t, cond), wrapper.predict(x, t, cond))]
            if frames:
                f = torch.stack([traced.encode_frame(first_step(obs, s)) for s in range(wrapper.n_obs_steps)], 1)
                checks.append(("combine_frames of encode_frame", traced.combine_frames(f), wrapper.encode(obs)))
            for name, a, e in checks:
                err = (a - e).abs().max().item() if a.shape == e.shape else float("inf")
                if not err <= 1e-5:
                    raise RuntimeError(f"the traced {name} differs from the eager module at batch {b} "
                                       f"(max abs {err:g}, shapes {tuple(a.shape)} / {tuple(e.shape)})")
    return traced


def torchscript_yaml(d: dict, device: str, threads: int, source: Optional[dict] = None) -> dict:
    """The expert.yaml of a torchscript folder from the keys shared with dp_native's (`d`)."""
    keep = ("modality", "cameras", "proprio_keys", "inputs", "cond_dim", "frame_dim", "action_dim", "horizon",
            "n_obs_steps", "n_action_steps", "dt", "schedule", "family", "family_params")
    out = {"format": FORMAT, "plugin": "torchscript", "module": MODULE, "device": device,
           "threads": threads}
    out.update({k: d[k] for k in keep if k in d})
    out["normalization"] = {"action": d["normalization"]["action"]}
    if source:
        out["source"] = source
    return out


def write_folder(traced: torch.jit.ScriptModule, meta: dict, out_dir: str, header: str) -> None:
    os.makedirs(out_dir, exist_ok=True)
    traced.save(os.path.join(out_dir, MODULE))
    with open(os.path.join(out_dir, "expert.yaml"), "w") as f:
        f.write(header)
        yaml.safe_dump(meta, f, sort_keys=False, default_flow_style=None, width=100)


def export(expert_dir: str, out_dir: str, device: str = "cpu", threads: int = 0) -> dict:
    model = load_expert(expert_dir)
    cfg = model.cfg
    wrapper = ExportedExpert(model, cfg.family.family).eval()
    traced = trace(wrapper, lambda b: reference_inputs(model, b, seed=b), model.cond_dim, cfg.horizon,
                   cfg.action_dim, cfg.family.family, cfg.schedule.num_train_timesteps)
    d = expert_dict(model)
    d["frame_dim"] = wrapper.frame_dim
    meta = torchscript_yaml(d, device, threads,
                            {"exported_from": os.path.basename(os.path.normpath(expert_dir)),
                             "by": "omnid_train.export_torchscript", "torch": str(torch.__version__)})
    write_folder(traced, meta, out_dir,
                 "# omnid torchscript expert (docs/torchscript.md), exported from an omnid_train expert.\n")
    return meta


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("expert_dir")
    ap.add_argument("out_dir")
    ap.add_argument("--device", default="cpu", help="cpu or cuda:N (written into expert.yaml)")
    ap.add_argument("--threads", type=int, default=0, help="libtorch intra-op threads (0: its default)")
    a = ap.parse_args(argv)
    try:
        meta = export(a.expert_dir, a.out_dir, a.device, a.threads)
    except (OSError, ValueError, RuntimeError, KeyError) as e:
        print(f"export_torchscript: {e}", file=sys.stderr)
        return 1
    print(f"{a.out_dir}: {meta['modality']} expert, family {meta.get('family', 'ddpm')}, "
          f"cond_dim {meta['cond_dim']}, device {meta['device']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
