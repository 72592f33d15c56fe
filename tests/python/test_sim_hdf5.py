"""omnid-sim demos writes robomimic's HDF5 layout (checked with h5py).

Finds the binary in $OMNID_BIN_DIR (default build/bin) and skips when it is not built.
"""
import json
import os
import subprocess
from pathlib import Path

import pytest

h5py = pytest.importorskip("h5py")
np = pytest.importorskip("numpy")

REPO = Path(__file__).resolve().parents[2]
BIN_DIR = Path(os.environ.get("OMNID_BIN_DIR", REPO / "build" / "bin"))
SIM = BIN_DIR / "omnid-sim"
CAMERAS = ("front", "side", "wrist")

pytestmark = pytest.mark.skipif(
    not SIM.exists(), reason=f"omnid-sim not built at {SIM} (set OMNID_BIN_DIR)"
)


@pytest.fixture(scope="module")
def lift_demos(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim") / "lift.hdf5"
    subprocess.run(
        [str(SIM), "demos", "--task", "lift", "--episodes", "2", "--seed", "5",
         "--out", str(out), "--quiet"],
        check=True, capture_output=True, timeout=120,
    )
    with h5py.File(out, "r") as f:
        yield f


def test_demos_follow_robomimic_layout(lift_demos):
    f = lift_demos
    data = f["data"]
    assert sorted(data.keys()) == ["demo_0", "demo_1"]
    total = 0
    for name in data:
        demo = data[name]
        t = demo["actions"].shape[0]
        assert demo.attrs["num_samples"] == t
        total += t
        assert demo["actions"].shape == (t, 4) and demo["actions"].dtype == np.float32
        obs = demo["obs"]
        for cam in CAMERAS:
            assert obs[f"{cam}_rgb"].shape == (t, 84, 84, 3)
            assert obs[f"{cam}_rgb"].dtype == np.uint8
            assert obs[f"{cam}_depth"].shape == (t, 84, 84)
            assert obs[f"{cam}_depth"].dtype == np.float32
            assert demo.attrs[f"{cam}_intrinsics"].shape == (4,)
            assert demo.attrs[f"{cam}_extrinsics"].shape == (4, 4)
        assert obs["eef_pos"].shape == (t, 3)
        assert obs["gripper"].shape == (t, 1)
        assert obs["cube_pos"].shape == (t, 3)
        assert obs["object"].shape == (t, 7)
        assert demo["states"].shape[0] == t
        assert demo["rewards"][-1] == 1.0 and demo["dones"][-1] == 1
    assert data.attrs["total"] == total
    env_args = json.loads(data.attrs["env_args"])
    assert env_args["env_kwargs"]["task"] == "lift"
    assert env_args["env_kwargs"]["camera_names"] == list(CAMERAS)
    assert "demo_0" in [n.decode() for n in f["mask/train"][:]]


def test_demos_hold_plausible_observations(lift_demos):
    demo = lift_demos["data/demo_0"]
    obs = demo["obs"]
    rgb = obs["front_rgb"][0]
    assert rgb.std() > 10, "front image looks blank"
    depth = obs["front_depth"][0]
    assert 0.3 < float(np.median(depth)) < 2.0  # metres
    fx, fy, cx, cy = demo.attrs["front_intrinsics"]
    assert fx == pytest.approx(fy) and cx == pytest.approx(41.5)
    extr = demo.attrs["front_extrinsics"]
    np.testing.assert_allclose(extr[3], [0, 0, 0, 1])
    np.testing.assert_allclose(extr[:3, :3] @ extr[:3, :3].T, np.eye(3), atol=1e-6)
    # The expert lifts the cube: its height rises over the demo, and actions track eef_pos.
    cube_z = obs["cube_pos"][:, 2]
    assert cube_z[-1] - cube_z[0] > 0.02  # last frame is the one before the final step
    gap = np.abs(demo["actions"][1:, :3] - obs["eef_pos"][1:]).max()
    assert gap < 0.05
    assert set(np.unique(np.sign(demo["actions"][:, 3]))) <= {-1.0, 1.0}


def test_seeded_demos_are_reproducible(lift_demos, tmp_path):
    out = tmp_path / "again.hdf5"
    subprocess.run(
        [str(SIM), "demos", "--task", "lift", "--episodes", "1", "--seed", "5",
         "--out", str(out), "--quiet"],
        check=True, capture_output=True, timeout=120,
    )
    with h5py.File(out, "r") as g:
        a, b = lift_demos["data/demo_0"], g["data/demo_0"]
        np.testing.assert_array_equal(a["actions"][:], b["actions"][:])
        np.testing.assert_array_equal(a["obs/front_rgb"][:], b["obs/front_rgb"][:])
