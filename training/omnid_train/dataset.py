"""Demonstrations in robomimic's HDF5 layout, preloaded into memory, sampled as Diffusion Policy does.

Layout (as omnid-sim writes it):
    data/demo_<i>/actions             (T, action_dim) float
    data/demo_<i>/obs/eef_pos         (T, 3)
    data/demo_<i>/obs/gripper         (T, 1)
    data/demo_<i>/obs/<cam>_rgb       (T, H, W, 3) uint8
    data/demo_<i>/obs/<cam>_depth     (T, H, W) float32 metres, 0 = no return
    data/demo_<i>/obs/<cam>_mask      (T, H, W) uint8 semantic labels, 0 = background (--masks)
    <cam>_intrinsics (fx, fy, cx, cy) and <cam>_extrinsics (4x4 world-from-camera): a per-step
    (a BEV expert reads them as <cam>_camera, 20 floats per step)
    dataset under obs/ if present (wrist cameras move), else an attribute of the demo group, else
    an attribute of `data`.
"""
import re
from typing import Dict, List, Optional

import h5py
import numpy as np
import torch

from .config import ExpertConfig
from .pointcloud import subsample, workspace_points_batch


def demo_names(f: h5py.File) -> List[str]:
    names = [k for k in f["data"].keys() if re.fullmatch(r"demo_\d+", k)]
    return sorted(names, key=lambda k: int(k.split("_")[1]))


def camera_param(f: h5py.File, demo: str, key: str, length: int, shape) -> np.ndarray:
    """A camera parameter per step, (length,) + shape, from the most specific place it is stored."""
    g = f["data"][demo]
    if "obs" in g and key in g["obs"]:
        a = np.asarray(g["obs"][key], dtype=np.float64)
        return a.reshape((length,) + tuple(shape))
    for holder in (g, f["data"]):
        if key in holder.attrs:
            a = np.asarray(holder.attrs[key], dtype=np.float64).reshape(shape)
            return np.broadcast_to(a, (length,) + tuple(shape))
    raise KeyError(f"{demo}: no {key} (obs dataset, demo attribute or data attribute)")


def lowdim_keys_in(path: str) -> List[str]:
    """Low-dimensional obs keys of the first demo (2-D float datasets), sorted; of the first file
    where path names several, comma-separated."""
    with h5py.File(path.split(",")[0], "r") as f:
        obs = f["data"][demo_names(f)[0]]["obs"]
        return sorted(k for k in obs.keys()
                      if obs[k].ndim <= 2 and not k.endswith(("_intrinsics", "_extrinsics")))


def downsample(images: np.ndarray, k: int) -> np.ndarray:
    """(T, kH, kW, C) uint8 -> (T, H, W, C): the mean of each k x k block, rounded (what the server's
    area resize of the high-resolution view gives the expert's low-resolution input)."""
    t, h, w, c = images.shape
    blocks = images.reshape(t, h // k, k, w // k, k, c).astype(np.uint32).sum(axis=(2, 4))
    return ((blocks + (k * k) // 2) // (k * k)).astype(np.uint8)


# Frames keep at most this many times num_points workspace points (a strided subset), so memory stays
# bounded when the workspace box includes large surfaces.
CLOUD_CAP_FACTOR = 4


class SequenceDataset:
    """All demos in memory as flat arrays; sample i is a horizon window of global frame indices.
    path is one HDF5 file or several, comma-separated (their episodes concatenated in order;
    max_demos applies to each).

    Windows follow Diffusion Policy's SequenceSampler: per episode of length L, starts run from
    -pad_before to L - horizon + pad_after (pad_before = n_obs_steps - 1, pad_after =
    n_action_steps - 1); frames outside the episode repeat its first or last frame.

    `pad_after` overrides that. With Diffusion Policy's n_action_steps - 1, the last horizon -
    n_action_steps - n_obs_steps + 1 frames of an episode (7 at 16 / 8 / 2) are never the frame a
    window acts from: harmless where a demo goes on
    past its goal, fatal where the goal is the last action (omnid-sim's demos end on the step that
    succeeds: stack's release). horizon - 1 makes every frame an observation, the last ones followed
    by the final action repeated (docs/training.md).
    """

    def __init__(self, path: str, cfg: ExpertConfig, max_demos: Optional[int] = None,
                 pad_after: Optional[int] = None):
        self.cfg = cfg
        if pad_after is not None and not 0 <= pad_after < cfg.horizon:
            raise ValueError(f"pad_after: {pad_after} is not in [0, horizon {cfg.horizon})")
        self.pad_after = cfg.n_action_steps - 1 if pad_after is None else pad_after
        arrays: Dict[str, list] = {"actions": [], "proprio": []}
        for k in cfg.lowdim.extra_keys:
            arrays[k] = []
        for cam in cfg.cameras if cfg.modality in ("rgb", "bev") else []:
            arrays[f"{cam}_rgb"] = []
            if cfg.modality == "rgb" and cfg.rgb.mask_labels:
                arrays[f"{cam}_mask"] = []
            if cfg.modality == "rgb" and cfg.rgb.hires_factor:
                arrays[f"{cam}_rgb_hi"] = []
            if cfg.modality == "bev":
                arrays[f"{cam}_camera"] = []
        clouds = []  # per frame, the workspace points (at most CLOUD_CAP_FACTOR * num_points)
        lengths = []
        for one in path.split(","):  # several files: their episodes in order
            with h5py.File(one, "r") as f:
                names = demo_names(f)[:max_demos]
                if not names:
                    raise ValueError(f"{one}: no data/demo_<i> groups")
                for name in names:
                    self._load_demo(f, name, arrays, clouds, lengths)
        self.data = {k: np.concatenate(v, axis=0) for k, v in arrays.items()}
        if cfg.modality in ("depth", "pointcloud"):
            counts = np.array([len(c) for c in clouds], dtype=np.int64)
            self.cloud_offsets = np.concatenate([[0], np.cumsum(counts)])
            self.cloud_points = (np.concatenate(clouds, axis=0) if counts.sum() else np.zeros((0, 3), np.float32))
        self.episode_lengths = lengths
        self.windows = self._windows(lengths)

    def _load_demo(self, f: h5py.File, name: str, arrays: Dict[str, list], clouds: list, lengths: list) -> None:
        """Appends one demo's frames to arrays (and its clouds, its length)."""
        cfg = self.cfg
        g = f["data"][name]
        actions = np.asarray(g["actions"], dtype=np.float32)
        n = actions.shape[0]
        lengths.append(n)
        arrays["actions"].append(actions)
        arrays["proprio"].append(np.concatenate(
            [np.asarray(g["obs"][k], dtype=np.float32).reshape(n, -1)
             for k in cfg.lowdim.proprio_keys], axis=1))
        for k in cfg.lowdim.extra_keys:
            arrays[k].append(np.asarray(g["obs"][k], dtype=np.float32).reshape(n, -1))
        if cfg.modality == "rgb":
            for cam in cfg.cameras:
                img = np.asarray(g["obs"][f"{cam}_rgb"], dtype=np.uint8)
                want = (cfg.rgb.image_height, cfg.rgb.image_width, 3)
                k = cfg.rgb.hires_factor
                if k:  # demos rendered at k times the size: they are the hi-res view
                    hi_want = (k * want[0], k * want[1], 3)
                    if img.shape[1:] != hi_want:
                        raise ValueError(f"{name}/obs/{cam}_rgb: a dual-resolution expert needs {hi_want} "
                                         f"images (omnid-sim demos --camera-size {cam}={hi_want[0]}), "
                                         f"got {img.shape[1:]}")
                    arrays[f"{cam}_rgb_hi"].append(img)
                    img = downsample(img, k)
                if img.shape[1:] != want:
                    raise ValueError(f"{name}/obs/{cam}_rgb: expected {want} images, got {img.shape[1:]}")
                arrays[f"{cam}_rgb"].append(img)
                if cfg.rgb.mask_labels:
                    key = f"{cam}_mask"
                    if key not in g["obs"]:
                        raise ValueError(f"{name}/obs/{key}: missing (record demos with omnid-sim --masks)")
                    mask = np.asarray(g["obs"][key], dtype=np.uint8)
                    if mask.shape != img.shape[:3]:
                        raise ValueError(f"{name}/obs/{key}: expected {img.shape[:3]}, got {mask.shape}")
                    arrays[key].append(mask)
        if cfg.modality == "bev":
            bv = cfg.bev
            for cam in cfg.cameras:
                img = np.asarray(g["obs"][f"{cam}_rgb"], dtype=np.uint8)
                want = (bv.image_height, bv.image_width, 3)
                if img.shape[1:] != want:
                    raise ValueError(f"{name}/obs/{cam}_rgb: expected {want} images, got {img.shape[1:]}")
                arrays[f"{cam}_rgb"].append(img)
                intr = camera_param(f, name, f"{cam}_intrinsics", n, (4,))
                extr = camera_param(f, name, f"{cam}_extrinsics", n, (4, 4))
                arrays[f"{cam}_camera"].append(
                    np.concatenate([intr, extr.reshape(n, 16)], axis=1).astype(np.float32))
        if cfg.modality in ("depth", "pointcloud"):
            p = cfg.pointcloud
            depths = [np.asarray(g["obs"][f"{cam}_depth"], dtype=np.float32) for cam in cfg.cameras]
            intr = [camera_param(f, name, f"{cam}_intrinsics", n, (4,)) for cam in cfg.cameras]
            extr = [camera_param(f, name, f"{cam}_extrinsics", n, (4, 4)) for cam in cfg.cameras]
            cap = CLOUD_CAP_FACTOR * p.num_points
            for pts in workspace_points_batch(depths, intr, extr, p.bounds_min, p.bounds_max):
                clouds.append(subsample(pts, cap) if len(pts) > cap else pts.astype(np.float32))

    def _windows(self, lengths: List[int]) -> np.ndarray:
        c = self.cfg
        pad_before, pad_after = c.n_obs_steps - 1, self.pad_after
        rows = []
        start = 0
        ar = np.arange(c.horizon)
        for n in lengths:
            for idx in range(-pad_before, n - c.horizon + pad_after + 1):
                rows.append(start + np.clip(idx + ar, 0, n - 1))
            start += n
        if not rows:
            raise ValueError(f"no training windows: episodes of lengths {lengths} are too short for "
                             f"horizon {c.horizon} with n_action_steps {c.n_action_steps}")
        return np.stack(rows).astype(np.int64)

    def __len__(self):
        return len(self.windows)

    def normalization(self) -> dict:
        from .normalize import stats
        norm = {"action": stats(self.data["actions"]), "proprio": stats(self.data["proprio"]),
                "extra": {k: stats(self.data[k]) for k in self.cfg.lowdim.extra_keys}}
        return norm

    def cloud(self, frame: int, rng: Optional[np.random.Generator]) -> np.ndarray:
        pts = self.cloud_points[self.cloud_offsets[frame]:self.cloud_offsets[frame + 1]]
        return subsample(pts, self.cfg.pointcloud.num_points, rng)

    def batch(self, ids: np.ndarray, rng: Optional[np.random.Generator] = None):
        """-> (obs dict of (B, n_obs_steps, ...) tensors, actions (B, horizon, action_dim)).

        Point clouds are subsampled at random with `rng` (as the server does), else strided."""
        frames = self.windows[ids]
        obs_frames = frames[:, :self.cfg.n_obs_steps]
        obs = {k: torch.from_numpy(v[obs_frames]) for k, v in self.data.items() if k != "actions"}
        if self.cfg.modality in ("depth", "pointcloud"):
            clouds = np.stack([self.cloud(f, rng) for f in obs_frames.reshape(-1)])
            obs["pointcloud"] = torch.from_numpy(clouds.reshape(obs_frames.shape + clouds.shape[1:]))
        return obs, torch.from_numpy(self.data["actions"][frames])
