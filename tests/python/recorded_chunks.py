"""Chunks recorded before a change to the request path, and the requests that made them.

    PYTHONPATH=build/python /usr/bin/python3 tests/python/recorded_chunks.py --frames DEMO.hdf5 --record

writes tests/data/recorded/frames.npz (five real omnid-sim lift frames: front and wrist at 168 x 168,
side at 84, with depth, masks, intrinsics and extrinsics) and tests/data/recorded/chunks.json (the
chunk each request below got from the shipped policies). test_recorded_chunks.py sends the same
requests and demands the same chunks: unary and StreamPredict, raw and PNG images."""
from __future__ import annotations

import argparse
import json
import pathlib
import sys
from typing import Dict, List

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from omnid_testing import DATA  # noqa: E402

RECORDED = DATA / "recorded"
CAMERAS = ("front", "side", "wrist")
# The shipped policies the recording covers: RGB + point cloud + learned and health gates at 50
# DDIM steps; the transformer consistency student; BEV; dual resolution (168 views); masks.
POLICIES = ("lift_gated", "lift_dit_cm_gated", "lift_bev", "lift_dual", "lift_mask", "stack_mask_pad_gated",
            "lift_flow_gated")


def frames_from_demo(path: str, first: int = 8, n: int = 5) -> Dict[str, np.ndarray]:
    import h5py

    with h5py.File(path) as f:
        d = f["data/demo_0"]
        o = d["obs"]
        out = {"proprio": np.concatenate([o["eef_pos"][first:first + n], o["gripper"][first:first + n]], 1)
               .astype(np.float32)}
        for c in CAMERAS:
            out[f"{c}_rgb"] = o[f"{c}_rgb"][first:first + n]
            out[f"{c}_depth"] = o[f"{c}_depth"][first:first + n].astype(np.float32)
            out[f"{c}_mask"] = o[f"{c}_mask"][first:first + n]
            out[f"{c}_extrinsics"] = o[f"{c}_extrinsics"][first:first + n].astype(np.float32)
            out[f"{c}_intrinsics"] = np.asarray(d.attrs[f"{c}_intrinsics"], np.float32)
    return out


def observation(frames: Dict[str, np.ndarray], i: int) -> dict:
    views = {c: dict(rgb=frames[f"{c}_rgb"][i], depth=frames[f"{c}_depth"][i], mask=frames[f"{c}_mask"][i],
                     intrinsics=[float(x) for x in frames[f"{c}_intrinsics"]],
                     extrinsics=frames[f"{c}_extrinsics"][i]) for c in CAMERAS}
    return dict(proprio=frames["proprio"][i], views=views)


def requests(frames) -> List[dict]:
    """(name, policy, kind, frames, seed, encoding): unary calls on frame pairs, and one session."""
    out = []
    for p in POLICIES:
        for i, enc in ((0, None), (2, "png")):
            out.append(dict(name=f"{p}/unary{i}{'_png' if enc else ''}", policy=p, kind="unary", frames=[i, i + 1],
                            seed=100 + i, encoding=enc))
        out.append(dict(name=f"{p}/stream", policy=p, kind="stream", frames=[0, 1, 2, 3, 4], seed=200, encoding=None))
    return out


def run(client, frames, req) -> List[List[float]]:
    """The chunks of one entry (one for unary, one per frame of a session)."""
    obs = [observation(frames, i) for i in req["frames"]]
    if req["kind"] == "unary":
        r = client.predict(req["policy"], obs, seed=req["seed"], robot_id="rec", episode_id="e",
                           image_encoding=req["encoding"])
        return [r.actions.astype(float).ravel().tolist()]
    chunks = []
    with client.session(req["policy"], robot_id="rec-" + req["policy"], episode_id="e") as s:
        for k, o in enumerate(obs):
            r = s.predict(o, seed=req["seed"] + k)
            chunks.append(r.actions.astype(float).ravel().tolist())
    return chunks


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", help="an omnid-sim lift demo HDF5 (front and wrist at 168) to take frames from")
    ap.add_argument("--record", action="store_true")
    a = ap.parse_args()
    from test_shipped_experts import shipped_config  # the shipped server.yaml, on loopback
    from omnid_testing import Server
    import tempfile

    RECORDED.mkdir(parents=True, exist_ok=True)
    if a.frames:
        np.savez_compressed(RECORDED / "frames.npz", **frames_from_demo(a.frames))
    frames = dict(np.load(RECORDED / "frames.npz"))
    with tempfile.TemporaryDirectory() as tmp:
        server = Server(shipped_config(pathlib.Path(tmp)))
        try:
            c = server.client()
            out = {r["name"]: run(c, frames, r) for r in requests(frames)}
            c.close()
        finally:
            server.stop()
    if a.record:
        (RECORDED / "chunks.json").write_text(json.dumps(out, indent=0))
        print(f"recorded {len(out)} entries in {RECORDED / 'chunks.json'}")


if __name__ == "__main__":
    main()
