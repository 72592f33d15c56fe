"""A BEV expert served with fewer cameras than it was trained on: the camera ablation of
docs/results.md ("BEV expert", one, two and three views).

    python3 -m omnid_train.bev_views config/models/lift_bev config/models/lift_bev_front --cameras front

The encoder's only per-view parameters are the rows of each OFG block's `cross.offsets` and
`cross.weights` (one per head, view, anchor and point); the backbone, the value projection and
everything after the cross-attention are shared by the views. Keeping the rows of the chosen views
gives the expert that reads only those cameras, and it computes exactly what the trained expert
computes when the dropped views see no anchor (their logits leave the softmax over views x points,
bev.py), which the check below asserts. So this is "trained on three views, served with fewer" (a
camera failure, or a robot with fewer cameras), not OmniD's ablation of training with fewer views.
"""
import argparse
import copy
import os
import sys

import torch

from .bev import bev_reference_points, crop_views, project
from .export import load_expert, save_expert
from .fixtures import look_at
from .policy import DiffusionPolicy


def subset_state_dict(state: dict, cfg, keep: list) -> dict:
    """The state dict of the same expert with only the views at indices `keep` (ordered)."""
    b, views = cfg.bev, len(cfg.cameras)
    idx = torch.tensor(keep)
    out = {}
    for k, v in state.items():
        per_view = None
        if ".cross.weights." in k:
            per_view = 1
        elif ".cross.offsets." in k:
            per_view = 2
        if per_view is None:
            out[k] = v.clone()
            continue
        rest = v.shape[1:]
        shaped = v.reshape((b.heads, views, b.anchors, b.points, per_view) + tuple(rest))
        out[k] = shaped.index_select(1, idx).reshape((-1,) + tuple(rest)).clone()
    return out


def subset_expert(model: DiffusionPolicy, cameras: list) -> DiffusionPolicy:
    cfg = model.cfg
    if cfg.modality != "bev":
        raise ValueError(f"modality is {cfg.modality!r}: only a bev expert has per-view attention")
    missing = [c for c in cameras if c not in cfg.cameras]
    if missing or not cameras or len(set(cameras)) != len(cameras):
        raise ValueError(f"--cameras {','.join(cameras)}: expected distinct cameras of {cfg.cameras}")
    keep = [cfg.cameras.index(c) for c in cameras]
    sub_cfg = copy.deepcopy(cfg)
    sub_cfg.cameras = list(cameras)
    sub = DiffusionPolicy(sub_cfg)
    sub.load_state_dict(subset_state_dict(model.state_dict(), cfg, keep), strict=True)
    return sub.eval()


def check_equivalent(model: DiffusionPolicy, sub: DiffusionPolicy, seed: int = 0) -> float:
    """Max |difference| of the two conditions on a random observation whose dropped views look
    away from the workspace (the trained expert then ignores them)."""
    cfg, b = model.cfg, model.cfg.bev
    g = torch.Generator().manual_seed(seed)
    t = cfg.n_obs_steps
    obs = {"proprio": torch.rand(1, t, cfg.proprio_dim, generator=g)}
    intr = torch.tensor([b.image_width * 0.9, b.image_width * 0.9, b.image_width / 2, b.image_height / 2])
    down = look_at((0.0, 0.0, 0.6), target=(0.0, 0.0, 0.0)).float()          # sees the workspace
    up = look_at((0.0, 0.0, 0.6), target=(0.0, 0.0, 2.0), up=(1.0, 0.0, 0.0)).float()  # sees no anchor
    for cam in cfg.cameras:
        obs[f"{cam}_rgb"] = torch.randint(0, 256, (1, t, b.image_height, b.image_width, 3), generator=g,
                                          dtype=torch.uint8)
        pose = down if cam in sub.cfg.cameras else up
        obs[f"{cam}_camera"] = torch.cat([intr, pose.reshape(-1)]).expand(1, t, 20).clone()
    sub_obs = {k: v for k, v in obs.items()
               if not any(k.startswith(c + "_") for c in cfg.cameras if c not in sub.cfg.cameras)}
    imgs = torch.stack([sub_obs[f"{c}_rgb"][0] for c in sub.cfg.cameras], 1)
    cams = torch.stack([sub_obs[f"{c}_camera"][0] for c in sub.cfg.cameras], 1)
    _, cropped = crop_views(imgs, cams, b.crop_height, b.crop_width, False)  # as encode() crops
    _, valid = project(bev_reference_points(b), cropped, b.crop_width, b.crop_height)
    if not valid.any():
        raise AssertionError("check_equivalent: no kept view sees an anchor, the check would prove nothing")
    with torch.no_grad():
        return (model.encode(obs) - sub.encode(sub_obs)).abs().max().item()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="omnid_train.bev_views", description=__doc__.split("\n\n")[0])
    ap.add_argument("src", help="a bev expert folder")
    ap.add_argument("out", help="the new expert folder")
    ap.add_argument("--cameras", required=True, help="comma-separated subset of the expert's cameras")
    a = ap.parse_args(argv)
    model = load_expert(a.src)
    try:
        sub = subset_expert(model, [c for c in a.cameras.split(",") if c])
    except ValueError as e:
        print(f"omnid_train.bev_views: {e}", file=sys.stderr)
        return 2
    err = check_equivalent(model, sub)
    if err > 1e-5:
        print(f"omnid_train.bev_views: the subset differs from the trained expert by {err:g}", file=sys.stderr)
        return 1
    training = {"bev_views_of": os.path.basename(os.path.normpath(a.src)), "cameras": sub.cfg.cameras}
    save_expert(sub, a.out, training=training)
    print(f"{a.out}: {model.cfg.modality} expert reading {','.join(sub.cfg.cameras)} "
          f"(condition equal to {a.src}'s with the other views blind, max diff {err:.2g})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
