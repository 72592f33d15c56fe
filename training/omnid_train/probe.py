"""Where does an expert send the gripper? An offline localization probe, in seconds.

    python3 -m omnid_train.probe --expert DIR --data demos.hdf5 [--demos 40] [--objects a_pos,b_pos]
                                 [--seed 0] [--json FILE]

For the first window of each of the first N demos (the episode's first observation, as a rollout
starts), the expert samples its action chunk; the probe measures the horizontal distance from the
chunk's last action to each object's initial position (obs keys `<object>_pos`; by default every
`*_pos` key but `eef_pos`, or the synthetic demos' `object`). omnid-sim's scripted demonstrations
cover the approach within one chunk, so the demonstrated chunk ends on the object to grasp (lift's
cube, stack's red cube) and the probe prints that too, as the reference. An expert whose chunk
lands centimetres away from the object cannot find it from what it sees, whatever its denoising
loss, and will fail closed loop (docs/results.md uses this to explain the stack table).

    python3 -m omnid_train.probe --release --expert DIR --data demos.hdf5 [--demos 40]

asks the other question a stack expert must answer: does it let go? omnid-sim's demos end on the
step that succeeds, for stack the one that opens the gripper over the block. For each demo and each
k = 1 .. horizon frames before that last frame, the expert samples a chunk from the window acting at
frame L-1-k, and the probe counts the chunks whose executed part (n_action_steps actions) opens the
gripper (action < 0), beside the demonstrated chunks (which open there iff k < n_action_steps).
"""
import argparse
import json
from typing import Dict, Optional

import h5py
import numpy as np
import torch

from .dataset import SequenceDataset, demo_names
from .export import load_expert


def first_windows(ds: SequenceDataset) -> np.ndarray:
    """Index of each episode's first window (its obs frames are the episode's first frame)."""
    starts = np.concatenate([[0], np.cumsum(ds.episode_lengths)])[:-1]
    return np.array([int(np.flatnonzero(ds.windows[:, 0] == s)[0]) for s in starts], dtype=np.int64)


def summarize(xy: np.ndarray, objects: Dict[str, np.ndarray], radius: float = 0.02) -> dict:
    """xy (N, 2) chunk ends; objects name -> (N, 2) positions. Per object: median and mean distance
    (cm), how many ends lie within `radius`, and how many have this object as the nearest."""
    names = list(objects)
    dist = np.stack([np.linalg.norm(xy - objects[k], axis=1) for k in names], axis=1)  # (N, K)
    nearest = np.argmin(dist, axis=1)
    return {k: {"median_cm": float(np.median(dist[:, j]) * 100), "mean_cm": float(dist[:, j].mean() * 100),
                "within": int(np.sum(dist[:, j] < radius)), "nearest": int(np.sum(nearest == j))}
            for j, k in enumerate(names)}


def object_keys(f: h5py.File, name: str) -> list:
    keys = sorted(k for k in f["data"][name]["obs"] if k.endswith("_pos") and k != "eef_pos")
    return keys or (["object"] if "object" in f["data"][name]["obs"] else [])


def probe(expert_dir: str, data: str, demos: int = 40, objects: Optional[list] = None, seed: int = 0,
          radius: float = 0.02) -> dict:
    model = load_expert(expert_dir).eval()
    ds = SequenceDataset(data, model.cfg, max_demos=demos)
    first = first_windows(ds)
    n = len(first)
    obs, _ = ds.batch(first, np.random.default_rng(seed))
    with torch.no_grad():
        pred = model.sample(obs, torch.Generator().manual_seed(seed)).numpy()
    with h5py.File(data, "r") as f:
        names = demo_names(f)[:n]
        keys = objects or object_keys(f, names[0])
        if not keys:
            raise ValueError(f"{data}: no object positions (obs keys '<object>_pos'); pass --objects")
        pos = {}
        for k in keys:
            if k not in f["data"][names[0]]["obs"]:
                raise ValueError(f"--objects: '{k}' is not an obs key of {data}")
            pos[k] = np.stack([np.asarray(f["data"][d]["obs"][k][0], dtype=np.float64)[:2] for d in names])
    demonstrated = ds.data["actions"][ds.windows[first, -1], :2]
    return {"expert": expert_dir, "data": data, "demos": n, "radius_cm": radius * 100,
            "chunk_step": int(model.cfg.horizon - 1),
            "expert_chunk": summarize(pred[:, -1, :2], pos, radius),
            "demonstrated_chunk": summarize(demonstrated, pos, radius)}


def release(expert_dir: str, data: str, demos: int = 40, seed: int = 0) -> dict:
    """Per k frames before each demo's last frame: how many sampled and demonstrated chunks open
    the gripper within the executed n_action_steps (docs/training.md, "Does the expert let go?")."""
    model = load_expert(expert_dir).eval()
    c = model.cfg
    ds = SequenceDataset(data, c, max_demos=demos, pad_after=c.horizon - 1)
    ends = np.cumsum(ds.episode_lengths) - 1
    acting = ds.windows[:, c.n_obs_steps - 1]
    ks = list(range(1, c.horizon + 1))
    ids, rows = [], []
    for e, end in enumerate(ends):
        start = end + 1 - ds.episode_lengths[e]
        for k in ks:
            if end - k < start:
                continue
            ids.append(int(np.flatnonzero(acting == end - k)[0]))
            rows.append(k)
    obs, actions = ds.batch(np.array(ids, dtype=np.int64), np.random.default_rng(seed))
    with torch.no_grad():
        pred = model.sample(obs, torch.Generator().manual_seed(seed)).numpy()
    lo, hi = c.n_obs_steps - 1, c.n_obs_steps - 1 + c.n_action_steps
    sampled = np.any(pred[:, lo:hi, -1] < 0, axis=1)
    shown = np.any(actions.numpy()[:, lo:hi, -1] < 0, axis=1)
    rows = np.array(rows)
    per_k = {int(k): {"chunks": int(np.sum(rows == k)), "expert_opens": int(np.sum(sampled[rows == k])),
                      "demonstrated_opens": int(np.sum(shown[rows == k]))} for k in ks}
    return {"expert": expert_dir, "data": data, "demos": len(ends), "n_action_steps": c.n_action_steps,
            "frames_before_end": per_k}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(prog="python3 -m omnid_train.probe", description=__doc__.split("\n")[0])
    ap.add_argument("--expert", required=True, help="an exported expert (expert.yaml + weights)")
    ap.add_argument("--data", required=True, help="demonstrations in omnid-sim's HDF5 layout")
    ap.add_argument("--demos", type=int, default=40, help="the first N demos (default 40)")
    ap.add_argument("--objects", default=None, help="comma-separated obs keys (default: every *_pos but eef_pos)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--radius-cm", type=float, default=2.0, help="'within' counts ends closer than this")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--json", default=None)
    ap.add_argument("--release", action="store_true",
                    help="instead: does the chunk open the gripper in the frames before each demo's end")
    a = ap.parse_args(argv)
    if a.demos < 1:
        raise SystemExit("--demos must be >= 1")
    torch.set_num_threads(max(1, a.threads))
    if a.release:
        r = release(a.expert, a.data, a.demos, a.seed)
        for k, s in r["frames_before_end"].items():
            print(f"{k:2d} frames before the end: expert opens in {s['expert_opens']:3d}/{s['chunks']}, "
                  f"demonstrated {s['demonstrated_opens']:3d}/{s['chunks']}")
    else:
        r = probe(a.expert, a.data, a.demos, a.objects.split(",") if a.objects else None, a.seed,
                  a.radius_cm / 100)
        for label in ("expert_chunk", "demonstrated_chunk"):
            for k, s in r[label].items():
                print(f"{label:19s} -> {k:14s} median {s['median_cm']:5.1f} cm, within {a.radius_cm:g} cm "
                      f"{s['within']}/{r['demos']}, nearest {s['nearest']}/{r['demos']}")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(r, f, indent=2)
    return r

if __name__ == "__main__":
    main()
