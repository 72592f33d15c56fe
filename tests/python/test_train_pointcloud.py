"""Depth to point cloud: the documented unprojection, crop and subsampling conventions."""
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "training"))

import numpy as np  # noqa: E402

from omnid_train import synth  # noqa: E402
from omnid_train.pointcloud import (depth_to_pointcloud, depth_to_pointcloud_batch, subsample,  # noqa: E402
                                    unproject)


def test_pixel_centre_is_at_integer_coordinates_and_y_points_down():
    depth = np.zeros((4, 6), np.float32)
    depth[1, 2] = 2.0   # row v=1, column u=2: on the principal point
    depth[3, 5] = 1.0   # to the right of and below it
    k = (10.0, 20.0, 2.0, 1.0)
    pts = unproject(depth, k, np.eye(4))
    np.testing.assert_allclose(pts, [[0.0, 0.0, 2.0], [(5 - 2) / 10, (3 - 1) / 20, 1.0]])


def test_extrinsics_are_world_from_camera():
    depth = np.full((1, 1), 1.0, np.float32)
    ext = np.eye(4)
    ext[:3, :3] = [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]  # camera looks along world +x
    ext[:3, 3] = [0.5, 0.0, 0.2]
    pts = unproject(depth, (1.0, 1.0, 0.0, 0.0), ext)
    np.testing.assert_allclose(pts, [[1.5, 0.0, 0.2]])


def test_invalid_depth_is_dropped_and_box_is_inclusive():
    depth = np.array([[0.0, np.nan, 1.0, -1.0, np.inf, 2.0]], np.float32)
    pc = depth_to_pointcloud([depth], [(1.0, 1.0, 0.0, 0.0)], [np.eye(4)], [-10, -10, 1.0], [10, 10, 1.0], 4)
    np.testing.assert_allclose(pc, np.tile([[2.0, 0.0, 1.0]], (4, 1)))


def test_subsampling_is_strided_or_cyclic_and_zero_when_empty():
    pts = np.arange(30, dtype=np.float64).reshape(10, 3)
    np.testing.assert_array_equal(subsample(pts, 4)[:, 0], pts[[0, 2, 5, 7], 0])
    np.testing.assert_array_equal(subsample(pts[:3], 5)[:, 0], pts[[0, 1, 2, 0, 1], 0])
    assert not subsample(np.zeros((0, 3)), 3).any()


def test_synthetic_cameras_agree_with_the_unprojection():
    """Points the synthetic front camera sees on the ball lie on the ball's surface."""
    k = synth.intrinsics()
    ext = synth.STATIC_CAMERAS["front"]
    target = np.array([0.05, -0.1, synth.TARGET_R])
    rgb, depth = synth.render(ext, k, target, np.array([0.0, 0.0, 0.3]), show_eef=True)
    red = (rgb[..., 0] > 200) & (rgb[..., 1] < 60)
    assert red.sum() > 10
    d = np.where(red, depth, 0)
    pts = unproject(d, k, ext)
    np.testing.assert_allclose(np.linalg.norm(pts - target, axis=1), synth.TARGET_R, atol=1e-6)
    table = unproject(np.where(~red & (depth > 0) & (rgb[..., 1] > 60) & (rgb[..., 1] < 200), depth, 0), k, ext)
    np.testing.assert_allclose(table[:, 2], 0.0, atol=1e-6)


def test_batched_and_single_observation_paths_agree():
    rng = np.random.default_rng(0)
    depths = [rng.uniform(0.2, 1.5, (3, 8, 10)).astype(np.float32) for _ in range(2)]
    intr = [np.tile([8.0, 9.0, 4.5, 3.5], (3, 1)) for _ in range(2)]
    extr = [np.tile(synth.look_at((1.0, 0.2 * c, 0.5), (0, 0, 0)), (3, 1, 1)) for c in range(2)]
    lo, hi = [-0.5, -0.5, -0.5], [0.5, 0.5, 0.5]
    batch = depth_to_pointcloud_batch(depths, intr, extr, lo, hi, 16)
    assert np.abs(batch).sum(axis=2).min() > 0  # every step kept points
    for t in range(3):
        single = depth_to_pointcloud([d[t] for d in depths], [k[t] for k in intr], [e[t] for e in extr], lo, hi, 16)
        np.testing.assert_array_equal(batch[t], single)


def test_random_subsampling_draws_distinct_points_and_cycles_when_short():
    rng = np.random.default_rng(0)
    pts = np.arange(300, dtype=np.float64).reshape(100, 3)
    out = subsample(pts, 40, rng)
    assert len(np.unique(out[:, 0])) == 40 and set(out[:, 0]) <= set(pts[:, 0])
    short = subsample(pts[:7], 20, rng)
    assert sorted(short[:7, 0]) == sorted(pts[:7, 0])  # a permutation of all points ...
    np.testing.assert_array_equal(short[7:14], short[:7])  # ... repeated cyclically
