"""What a BEV expert's map attends to, for one demonstration frame (docs/results.md, "BEV expert").

    python3 -m omnid_train.bev_attention config/models/lift_bev runs/data/lift.hdf5 \
        --demo 0 --frame 20 --png docs/results/lift_bev_attention.png

Top row: each view's centre crop as the encoder sees it, with the sampling points of the last OFG
block for the BEV cell under the cube (dots, area proportional to their attention weight summed
over heads and anchors; crosses: that cell's anchors projected with the frame's own cameras).
Bottom row: for every BEV cell, the share of its attention that went to each view (colour: red
front, green side, blue wrist, in `cameras` order), the first principal component of the final
BEV features over the cells, and each cell's cosine similarity to the cube cell's feature; the cube's true position is the white circle, the gripper's the
white triangle. Prints the per-view shares of the cube's cell.
"""
import argparse
import sys

import h5py
import numpy as np
import torch

from .bev import crop_views
from .dataset import SequenceDataset, demo_names
from .export import load_expert


def frame_obs(ds: SequenceDataset, episode: int, frame: int, n_obs: int) -> dict:
    """The (1, n_obs, ...) observation whose newest step is `frame` of episode `episode`."""
    start = int(sum(ds.episode_lengths[:episode]))
    n = ds.episode_lengths[episode]
    steps = [start + min(max(frame - k, 0), n - 1) for k in reversed(range(n_obs))]
    return {k: torch.from_numpy(v[steps][None]) for k, v in ds.data.items() if k != "actions"}


def trace(model, obs):
    """Runs the expert's encoder on obs, recording every OFG block's cross-attention; returns the
    cropped images and cameras, the BEV maps and the records."""
    enc = model.obs_encoder.bev
    records = []
    for blk in enc.blocks:
        blk.cross.trace = records
    try:
        with torch.no_grad():
            cfg = model.cfg
            t = cfg.n_obs_steps
            imgs = torch.stack([obs[f"{c}_rgb"].reshape((t,) + obs[f"{c}_rgb"].shape[2:]) for c in cfg.cameras], 1)
            cams = torch.stack([obs[f"{c}_camera"].reshape(t, 20) for c in cfg.cameras], 1)
            x, cam = crop_views(imgs, cams, cfg.bev.crop_height, cfg.bev.crop_width, False)
            bev = enc.bev(x, cam)
    finally:
        for blk in enc.blocks:
            blk.cross.trace = None
    return x, cam, bev, records


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="omnid_train.bev_attention", description=__doc__.split("\n\n")[0])
    ap.add_argument("expert")
    ap.add_argument("data", help="demonstrations (robomimic HDF5) with the expert's cameras")
    ap.add_argument("--demo", type=int, default=0)
    ap.add_argument("--frame", type=int, default=20)
    ap.add_argument("--png", required=True)
    ap.add_argument("--target-key", default="cube_pos", help="obs key whose first three values are the object's position")
    a = ap.parse_args(argv)

    model = load_expert(a.expert)
    cfg, b = model.cfg, model.cfg.bev
    if cfg.modality != "bev":
        print(f"omnid_train.bev_attention: {a.expert} is a {cfg.modality} expert, not bev", file=sys.stderr)
        return 2
    ds = SequenceDataset(a.data, cfg, max_demos=a.demo + 1)
    if a.demo >= len(ds.episode_lengths) or not 0 <= a.frame < ds.episode_lengths[a.demo]:
        print(f"omnid_train.bev_attention: --demo {a.demo} --frame {a.frame}: out of range", file=sys.stderr)
        return 2
    with h5py.File(a.data, "r") as f:
        g = f["data"][demo_names(f)[a.demo]]["obs"]
        if a.target_key not in g:
            print(f"omnid_train.bev_attention: --target-key {a.target_key}: no obs/{a.target_key} in {a.data}",
                  file=sys.stderr)
            return 2
        cube = np.asarray(g[a.target_key][a.frame], dtype=np.float64)[:3]
        eef = np.asarray(g["eef_pos"][a.frame], dtype=np.float64)
    obs = frame_obs(ds, a.demo, a.frame, cfg.n_obs_steps)
    x, cam, bev, records = trace(model, obs)
    last = records[-1]
    newest = cfg.n_obs_steps - 1
    loc = last["loc"][newest].numpy()        # (Q, H, V, A, P, 2), normalized crop coordinates
    w = last["weight"][newest].numpy()       # (Q, H, V, A, P)
    valid = last["valid"][newest].numpy()    # (Q, V, A)
    nx, ny, views = b.nx, b.ny, len(cfg.cameras)
    cell = lambda p: (int(np.clip((p[0] - b.bounds_min[0]) / (b.bounds_max[0] - b.bounds_min[0]) * nx, 0, nx - 1)),
                      int(np.clip((p[1] - b.bounds_min[1]) / (b.bounds_max[1] - b.bounds_min[1]) * ny, 0, ny - 1)))
    ci, cj = cell(cube)
    q = cj * nx + ci
    share = w.sum(axis=(1, 3, 4))            # (Q, V): attention mass per view
    total = share.sum(axis=1, keepdims=True)
    share_n = np.where(total > 0, share / np.maximum(total, 1e-12), 0)
    print(f"cube at ({cube[0]:.3f}, {cube[1]:.3f}, {cube[2]:.3f}) -> BEV cell (i={ci}, j={cj}); its attention by view: "
          + ", ".join(f"{c} {100 * share_n[q, v]:.0f} %" for v, c in enumerate(cfg.cameras)))

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    cols = max(views, 3)
    fig, ax = plt.subplots(2, cols, figsize=(3.2 * cols, 6.6))
    from .bev import bev_reference_points, project
    ref_u, ref_ok = project(bev_reference_points(b), cam[newest:newest + 1], b.crop_width, b.crop_height)
    ref_u, ref_ok = ref_u[0].numpy(), ref_ok[0].numpy()   # (V, Q, A, 2), (V, Q, A)
    for v, c in enumerate(cfg.cameras):
        axv = ax[0, v]
        img = x[newest, v].permute(1, 2, 0).numpy()
        axv.imshow(img, extent=(0, 1, 1, 0))
        pts = loc[q, :, v].reshape(-1, 2)
        ww = w[q, :, v].reshape(-1)
        keep = ww > 0
        axv.scatter(pts[keep, 0], pts[keep, 1], s=1200 * ww[keep], c="yellow", edgecolors="black", linewidths=0.5)
        ok = ref_ok[v, q]
        axv.scatter(ref_u[v, q, ok, 0], ref_u[v, q, ok, 1], marker="x", c="red", s=25)
        axv.set_xlim(0, 1), axv.set_ylim(1, 0)
        axv.set_title(f"{c}: {100 * share_n[q, v]:.0f} % of the cube cell's attention", fontsize=9)
        axv.axis("off")
    for v in range(views, cols):
        ax[0, v].axis("off")
    extent = (b.bounds_min[0], b.bounds_max[0], b.bounds_min[1], b.bounds_max[1])
    rgb = np.zeros((ny * nx, 3))
    rgb[:, :min(views, 3)] = share_n[:, :3]
    feat = bev[newest].reshape(bev.shape[1], -1).T.numpy()          # (Q, d)
    centred = feat - feat.mean(axis=0)
    pc1 = np.linalg.svd(centred, full_matrices=False)[2][0]
    unit = feat / np.maximum(np.linalg.norm(feat, axis=1, keepdims=True), 1e-12)
    panels = [(rgb.reshape(ny, nx, 3), "attention share by view (R front, G side, B wrist)", None),
              ((centred @ pc1).reshape(ny, nx), "BEV features: first principal component", "coolwarm"),
              ((unit @ unit[q]).reshape(ny, nx), "cosine similarity to the cube's cell", "viridis")]
    for k, (im, title, cmap) in enumerate(panels):
        axk = ax[1, k]
        shown = axk.imshow(im, origin="lower", extent=extent, cmap=cmap, interpolation="nearest")
        if cmap:
            fig.colorbar(shown, ax=axk, fraction=0.046)
        axk.scatter([cube[0]], [cube[1]], s=90, facecolors="none", edgecolors="white", linewidths=1.5)
        axk.scatter([eef[0]], [eef[1]], s=60, marker="^", facecolors="none", edgecolors="white", linewidths=1.2)
        axk.set_title(title, fontsize=9)
        axk.set_xlabel("x (m)"), axk.set_ylabel("y (m)")
    fig.suptitle(f"{a.expert}: demo {a.demo}, frame {a.frame}, last OFG block", fontsize=10)
    fig.tight_layout()
    fig.savefig(a.png, dpi=110)
    print(f"wrote {a.png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
