"""Training windows at an episode's end: Diffusion Policy's padding and --pad-after."""
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "training"))

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402

from omnid_train import synth  # noqa: E402
from omnid_train.dataset import SequenceDataset  # noqa: E402
from omnid_train.fixtures import small_expert  # noqa: E402

torch.set_num_threads(1)


def current_frames(ds):
    """Per window, the frame the policy acts from (its last observation)."""
    return ds.windows[:, ds.cfg.n_obs_steps - 1]


@pytest.fixture
def demos(tmp_path):
    path = tmp_path / "demos.hdf5"
    synth.write(str(path), demos=3, seed=5, cameras=())
    return str(path)


def test_default_padding_never_observes_the_last_frames(demos):
    cfg = small_expert("state").cfg
    ds = SequenceDataset(demos, cfg)
    ends = np.cumsum(ds.episode_lengths) - 1
    seen = set(current_frames(ds).tolist())
    # DP's sampler: the last current frame is L - horizon + n_action_steps - 1 + n_obs_steps - 1
    missing = cfg.horizon - cfg.n_action_steps - cfg.n_obs_steps + 1
    assert missing > 0
    for end in ends:
        assert end not in seen
        assert end - missing in seen
        assert all(end - k not in seen for k in range(missing))


def test_pad_after_horizon_minus_one_observes_every_frame_then_repeats_the_last_action(demos):
    cfg = small_expert("state").cfg
    ds = SequenceDataset(demos, cfg, pad_after=cfg.horizon - 1)
    total = int(np.sum(ds.episode_lengths))
    assert set(current_frames(ds).tolist()) == set(range(total))
    ends = np.cumsum(ds.episode_lengths) - 1
    last = ds.windows[current_frames(ds) == ends[0]]
    # from the final frame on, every action of the chunk is the episode's final action
    assert np.all(last[:, cfg.n_obs_steps - 1:] == ends[0])
    _, actions = ds.batch(np.flatnonzero(current_frames(ds) == ends[0]))
    final = torch.from_numpy(ds.data["actions"][ends[0]])
    assert torch.equal(actions[0, -1], final)
    # the default has fewer windows: the same starts, minus the ones past L - horizon + n_action_steps - 1
    assert len(ds) - len(SequenceDataset(demos, cfg)) == 3 * (cfg.horizon - cfg.n_action_steps)


@pytest.mark.parametrize("bad", [-1, 16])
def test_pad_after_out_of_range_names_the_field(demos, bad):
    cfg = small_expert("state").cfg
    assert cfg.horizon == 16
    with pytest.raises(ValueError, match="pad_after"):
        SequenceDataset(demos, cfg, pad_after=bad)


def test_release_probe_counts_chunks_that_open_before_the_end(tmp_path):
    import h5py

    from omnid_train import probe
    from omnid_train.export import save_expert

    path = tmp_path / "demos.hdf5"
    synth.write(str(path), demos=3, seed=6, cameras=())
    with h5py.File(path, "r+") as f:  # closed throughout, then the last command opens: a stack demo
        for name in f["data"]:
            a = f["data"][name]["actions"]
            g = np.ones(a.shape[0], dtype=np.float32)
            g[-1] = -1.0
            a[:, 3] = g
    expert = tmp_path / "expert"
    model = small_expert("state")
    save_expert(model, str(expert))
    r = probe.main(["--release", "--expert", str(expert), "--data", str(path), "--threads", "1"])
    per_k = r["frames_before_end"]
    n = model.cfg.n_action_steps
    assert sorted(per_k) == list(range(1, model.cfg.horizon + 1))
    for k, s in per_k.items():
        assert s["chunks"] == 3
        # the acting frame L-1-k executes frames L-1-k .. L-2-k+n: the open one iff k < n
        assert s["demonstrated_opens"] == (3 if k < n else 0), k
        assert 0 <= s["expert_opens"] <= 3


def test_several_files_train_as_one_set_with_windows_inside_each_episode(demos, tmp_path):
    other = tmp_path / "other.hdf5"
    synth.write(str(other), demos=2, seed=9, cameras=())
    cfg = small_expert("state").cfg
    one, two = SequenceDataset(demos, cfg), SequenceDataset(str(other), cfg)
    both = SequenceDataset(f"{demos},{other}", cfg)
    assert both.episode_lengths == one.episode_lengths + two.episode_lengths
    assert len(both) == len(one) + len(two)
    n = int(np.sum(one.episode_lengths))
    np.testing.assert_array_equal(both.data["actions"][:n], one.data["actions"])
    np.testing.assert_array_equal(both.data["actions"][n:], two.data["actions"])
    # the second file's windows are its own, moved by the first file's frames
    np.testing.assert_array_equal(both.windows[len(one):], two.windows + n)
    # max_demos counts in each file
    assert len(SequenceDataset(f"{demos},{other}", cfg, max_demos=1).episode_lengths) == 2
    with pytest.raises(OSError):
        SequenceDataset(f"{demos},{tmp_path / 'missing.hdf5'}", cfg)
