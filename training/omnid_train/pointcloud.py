"""Depth images to the fixed-size world-frame point cloud the point-cloud experts read.

This is the reference the server's preprocessing replicates (docs/training.md, "Point clouds"):

1. Pixel (u, v) = (column, row), row 0 at the top, has its centre at image coordinates (u, v)
   (OpenCV: integer coordinates are pixel centres). With depth z in metres (distance along the
   camera's +z axis, not along the ray): x_c = (u - cx) * z / fx, y_c = (v - cy) * z / fy, z_c = z.
   Camera frame: x right, y down, z forward.
2. Pixels with z <= 0 or z not finite are dropped.
3. p_world = R p_c + t with [R t; 0 1] the 4x4 world-from-camera extrinsics.
4. Points with bounds_min <= p <= bounds_max on every axis (inclusive) are kept.
5. Cameras are concatenated in the listed order, each in row-major pixel order (v, then u).
6. M kept points to exactly N. Training (and the server) draws take = min(M, N) distinct points in
   random order and repeats them cyclically: point k = chosen[k mod take]. The deterministic
   reference (rng=None) takes indices floor(k * M / N) if M >= N, else k mod M. M == 0 gives N
   points (0, 0, 0).
"""
from typing import List, Optional, Sequence

import numpy as np


def unproject(depth: np.ndarray, intrinsics: Sequence[float], extrinsics: np.ndarray) -> np.ndarray:
    """depth (H, W) metres -> (M, 3) world points of the valid pixels, row-major order."""
    fx, fy, cx, cy = [float(v) for v in intrinsics]
    h, w = depth.shape
    v, u = np.mgrid[0:h, 0:w]
    z = depth.astype(np.float64)
    valid = np.isfinite(z) & (z > 0)
    z = z[valid]
    xc = (u[valid] - cx) * z / fx
    yc = (v[valid] - cy) * z / fy
    pc = np.stack([xc, yc, z], axis=1)
    ext = np.asarray(extrinsics, dtype=np.float64).reshape(4, 4)
    return pc @ ext[:3, :3].T + ext[:3, 3]


def crop_to_box(points: np.ndarray, bounds_min, bounds_max) -> np.ndarray:
    lo = np.asarray(bounds_min, dtype=np.float64)
    hi = np.asarray(bounds_max, dtype=np.float64)
    keep = np.all((points >= lo) & (points <= hi), axis=1)
    return points[keep]


def subsample(points: np.ndarray, num_points: int, rng: Optional[np.random.Generator] = None) -> np.ndarray:
    """M points -> exactly num_points (float32); M == 0 gives zeros.

    rng None (the deterministic reference): indices floor(k * M / N) if M >= N, else k mod M.
    rng given (training, and the server's semantics): take = min(M, N) distinct indices in random
    order, point k = chosen[k mod take].
    """
    m = points.shape[0]
    if m == 0:
        return np.zeros((num_points, 3), dtype=np.float32)
    k = np.arange(num_points, dtype=np.int64)
    if rng is None:
        idx = (k * m) // num_points if m >= num_points else k % m
    else:
        take = min(m, num_points)
        chosen = rng.choice(m, size=take, replace=False) if take < m else rng.permutation(m)
        idx = chosen[k % take]
    return points[idx].astype(np.float32)


def workspace_points_batch(depths: Sequence[np.ndarray], intrinsics: Sequence[np.ndarray],
                           extrinsics: Sequence[np.ndarray], bounds_min, bounds_max) -> List[np.ndarray]:
    """Steps 1-5 for T steps at once: depths[c] (T, H, W), intrinsics[c] (T, 4), extrinsics[c]
    (T, 4, 4) -> T arrays (M_t, 3) float64 of the kept world points, cameras in order."""
    lo = np.asarray(bounds_min, dtype=np.float64)
    hi = np.asarray(bounds_max, dtype=np.float64)
    per_cam_pts, per_cam_keep = [], []
    for depth, intr, ext in zip(depths, intrinsics, extrinsics):
        t, h, w = depth.shape
        intr = np.asarray(intr, dtype=np.float64).reshape(t, 4)
        ext = np.asarray(ext, dtype=np.float64).reshape(t, 4, 4)
        v, u = np.mgrid[0:h, 0:w]
        z = depth.astype(np.float64).reshape(t, h * w)
        valid = np.isfinite(z) & (z > 0)
        z = np.where(valid, z, 0.0)
        fx, fy, cx, cy = (intr[:, i:i + 1] for i in range(4))
        xc = (u.reshape(1, -1) - cx) * z / fx
        yc = (v.reshape(1, -1) - cy) * z / fy
        pc = np.stack([xc, yc, z], axis=2)  # (T, HW, 3)
        pw = np.einsum("tij,tnj->tni", ext[:, :3, :3], pc) + ext[:, None, :3, 3]
        keep = valid & np.all((pw >= lo) & (pw <= hi), axis=2)
        per_cam_pts.append(pw)
        per_cam_keep.append(keep)
    pts = np.concatenate(per_cam_pts, axis=1)
    keep = np.concatenate(per_cam_keep, axis=1)
    return [pts[i][keep[i]] for i in range(pts.shape[0])]


def depth_to_pointcloud_batch(depths: Sequence[np.ndarray], intrinsics: Sequence[np.ndarray],
                              extrinsics: Sequence[np.ndarray], bounds_min, bounds_max,
                              num_points: int, rng: Optional[np.random.Generator] = None) -> np.ndarray:
    """-> (T, num_points, 3) float32; see workspace_points_batch and subsample."""
    pts = workspace_points_batch(depths, intrinsics, extrinsics, bounds_min, bounds_max)
    return np.stack([subsample(p, num_points, rng) for p in pts])


def depth_to_pointcloud(depths: Sequence[np.ndarray], intrinsics: Sequence[Sequence[float]],
                        extrinsics: Sequence[np.ndarray], bounds_min, bounds_max,
                        num_points: int, rng: Optional[np.random.Generator] = None) -> np.ndarray:
    """One observation's cameras, depths[c] (H, W) -> (num_points, 3) float32 world-frame points."""
    return depth_to_pointcloud_batch([np.asarray(d)[None] for d in depths],
                                     [np.asarray(k, dtype=np.float64)[None] for k in intrinsics],
                                     [np.asarray(e, dtype=np.float64)[None] for e in extrinsics],
                                     bounds_min, bounds_max, num_points, rng)[0]
