"""Synthetic demonstrations in omnid-sim's HDF5 layout, for tests and smoke runs.

    python3 -m omnid_train.synth --out demos.hdf5 [--demos 20] [--seed 0]

A pick task on a table (the plane z = 0): a red ball (radius 0.04) lies at a random spot; a scripted
gripper (green ball, radius 0.025) moves above it, descends, closes and lifts it. Actions are
(x, y, z, gripper command in {-1, 1}): the eef position commanded for the next step, which the eef
reaches. Three cameras are
ray-cast exactly (front and side static, wrist on the eef looking down), so RGB, depth and the
intrinsics/extrinsics agree with the unprojection convention of omnid_train.pointcloud. The
object's position is written as the low-dimensional obs key `object`.
"""
import argparse

import h5py
import numpy as np

SIZE = 84
FOVY_DEG = 60.0
TARGET_R = 0.04
EEF_R = 0.025
MAX_DEPTH = 3.0


def intrinsics(size: int = SIZE, fovy_deg: float = FOVY_DEG) -> np.ndarray:
    f = (size / 2) / np.tan(np.deg2rad(fovy_deg) / 2)
    c = (size - 1) / 2  # the image centre in OpenCV's pixel-centre convention
    return np.array([f, f, c, c], dtype=np.float64)


def look_at(eye, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """4x4 world-from-camera, OpenCV axes: z forward, x right, y down."""
    eye = np.asarray(eye, dtype=np.float64)
    fwd = np.asarray(target, dtype=np.float64) - eye
    fwd /= np.linalg.norm(fwd)
    right = np.cross(fwd, up)
    if np.linalg.norm(right) < 1e-6:
        right = np.cross(fwd, (1.0, 0.0, 0.0))
    right /= np.linalg.norm(right)
    down = np.cross(fwd, right)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = right, down, fwd, eye
    return m


STATIC_CAMERAS = {"front": look_at((0.6, 0.0, 0.5), (0.0, 0.0, 0.05)),
                  "side": look_at((0.0, 0.6, 0.5), (0.0, 0.0, 0.05))}


def wrist_extrinsics(eef: np.ndarray) -> np.ndarray:
    return look_at(eef + np.array([0.0, 0.0, EEF_R + 0.005]), eef + np.array([0.0, 0.0, -1.0]))


def _sphere_hit(origin, dirs, centre, radius):
    oc = origin - centre
    a = np.einsum("...i,...i->...", dirs, dirs)
    b = np.einsum("...i,...i->...", dirs, oc)
    c = oc @ oc - radius ** 2
    disc = b * b - a * c
    s = (-b - np.sqrt(np.maximum(disc, 0))) / a
    return np.where((disc >= 0) & (s > 0), s, np.inf)


def render(ext: np.ndarray, k: np.ndarray, target: np.ndarray, eef: np.ndarray, show_eef: bool):
    """-> rgb (H, W, 3) uint8, depth (H, W) float32 z-depth metres (0 = no return)."""
    fx, fy, cx, cy = k
    v, u = np.mgrid[0:SIZE, 0:SIZE]
    d_cam = np.stack([(u - cx) / fx, (v - cy) / fy, np.ones_like(u, dtype=np.float64)], axis=-1)
    dirs = d_cam @ ext[:3, :3].T  # ray parameter s is then the z-depth
    origin = ext[:3, 3]
    s_table = np.where(dirs[..., 2] < 0, -origin[2] / np.where(dirs[..., 2] < 0, dirs[..., 2], -1), np.inf)
    s_target = _sphere_hit(origin, dirs, target, TARGET_R)
    s_eef = _sphere_hit(origin, dirs, eef, EEF_R) if show_eef else np.full_like(s_table, np.inf)
    s = np.minimum(np.minimum(s_table, s_target), s_eef)
    hit = np.isfinite(s) & (s < MAX_DEPTH)
    rgb = np.zeros((SIZE, SIZE, 3), dtype=np.float64)
    p = origin + dirs * np.where(hit, s, 0)[..., None]
    checker = ((np.floor(p[..., 0] / 0.1) + np.floor(p[..., 1] / 0.1)) % 2)[..., None]
    rgb = np.where((s == s_table)[..., None], 0.45 + 0.15 * checker, rgb)
    rgb = np.where((s == s_target)[..., None], np.array([0.85, 0.1, 0.1]), rgb)
    rgb = np.where((s == s_eef)[..., None], np.array([0.1, 0.8, 0.2]), rgb)
    rgb = np.where(hit[..., None], rgb, 0.0)
    depth = np.where(hit, s, 0.0).astype(np.float32)
    return (np.clip(rgb, 0, 1) * 255).astype(np.uint8), depth


def scripted_episode(rng: np.random.Generator, max_steps: int = 64):
    target = np.array([rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2), TARGET_R])
    eef = np.array([rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2), rng.uniform(0.15, 0.3)])
    grip = -1.0
    eefs, grips, objs, acts = [], [], [], []
    phase, hold = 0, 0
    for _ in range(max_steps):
        if phase == 0:
            goal, cmd = target + np.array([0, 0, 0.1]), -1.0
            if np.linalg.norm(goal - eef) < 0.01:
                phase = 1
        if phase == 1:
            goal, cmd = target + np.array([0, 0, 0.01]), -1.0
            if np.linalg.norm(goal - eef) < 0.008:
                phase = 2
        if phase == 2:
            goal, cmd = eef.copy(), 1.0
            hold += 1
            if hold >= 3:
                phase = 3
        if phase == 3:
            goal, cmd = np.array([target[0], target[1], 0.3]), 1.0
        delta = np.clip(0.4 * (goal - eef), -0.02, 0.02) + rng.normal(0, 0.002, 3)
        eefs.append(eef.copy()); grips.append([grip]); objs.append(target.copy())
        acts.append(np.concatenate([eef + delta, [cmd]]))  # absolute eef target, as omnid-sim
        eef = eef + delta
        grip = grip + 0.5 * (cmd - grip)
        if phase == 3:
            target = np.array([eef[0], eef[1], eef[2] - 0.01 - TARGET_R + 0.0])
            if eef[2] > 0.28:
                break
    return (np.array(eefs), np.array(grips), np.array(objs), np.array(acts))


def write(path: str, demos: int = 20, seed: int = 0, cameras=("front", "side", "wrist")):
    rng = np.random.default_rng(seed)
    k = intrinsics()
    with h5py.File(path, "w") as f:
        data = f.create_group("data")
        total = 0
        for cam in cameras:
            data.attrs[f"{cam}_intrinsics"] = k
            if cam in STATIC_CAMERAS:
                data.attrs[f"{cam}_extrinsics"] = STATIC_CAMERAS[cam]
        for i in range(demos):
            eefs, grips, objs, acts = scripted_episode(rng)
            n = len(acts)
            g = data.create_group(f"demo_{i}")
            g.attrs["num_samples"] = n
            g.create_dataset("actions", data=acts.astype(np.float32))
            obs = g.create_group("obs")
            obs.create_dataset("eef_pos", data=eefs.astype(np.float32))
            obs.create_dataset("gripper", data=grips.astype(np.float32))
            obs.create_dataset("object", data=objs.astype(np.float32))
            for cam in cameras:
                rgbs, depths, exts = [], [], []
                for t in range(n):
                    ext = STATIC_CAMERAS[cam] if cam in STATIC_CAMERAS else wrist_extrinsics(eefs[t])
                    rgb, depth = render(ext, k, objs[t], eefs[t], show_eef=cam in STATIC_CAMERAS)
                    rgbs.append(rgb); depths.append(depth); exts.append(ext)
                obs.create_dataset(f"{cam}_rgb", data=np.stack(rgbs), compression="gzip", compression_opts=1)
                obs.create_dataset(f"{cam}_depth", data=np.stack(depths), compression="gzip", compression_opts=1)
                if cam not in STATIC_CAMERAS:
                    obs.create_dataset(f"{cam}_extrinsics", data=np.stack(exts).astype(np.float32))
                    g.attrs[f"{cam}_extrinsics"] = exts[0]
            total += n
        data.attrs["total"] = total
        data.attrs["env_args"] = '{"env_name": "omnid_train.synth", "type": "synthetic"}'


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--demos", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--cameras", default="front,side,wrist")
    a = ap.parse_args(argv)
    write(a.out, a.demos, a.seed, tuple(c for c in a.cameras.split(",") if c))


if __name__ == "__main__":
    main()
