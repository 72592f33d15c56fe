"""The localization probe: its summary arithmetic, and a run on synthetic demos."""
import json
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "training"))

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402

from omnid_train import probe, synth  # noqa: E402
from omnid_train.export import save_expert  # noqa: E402
from omnid_train.fixtures import small_expert  # noqa: E402

torch.set_num_threads(1)


def test_summary_counts_distances_within_and_nearest():
    ends = np.array([[0.0, 0.0], [0.1, 0.0], [0.0, 0.3]])
    objects = {"a_pos": np.array([[0.0, 0.01], [0.0, 0.0], [0.0, 0.0]]),
               "b_pos": np.array([[0.2, 0.0], [0.1, 0.015], [0.0, 0.25]])}
    s = probe.summarize(ends, objects, radius=0.02)
    # distances to a: 1, 10, 30 cm; to b: 20, 1.5, 5 cm
    assert s["a_pos"]["median_cm"] == pytest.approx(10.0)
    assert s["b_pos"]["median_cm"] == pytest.approx(5.0)
    assert s["a_pos"]["mean_cm"] == pytest.approx(41.0 / 3)
    assert (s["a_pos"]["within"], s["b_pos"]["within"]) == (1, 1)
    assert (s["a_pos"]["nearest"], s["b_pos"]["nearest"]) == (1, 2)


def test_first_windows_start_each_episode(tmp_path):
    path = tmp_path / "demos.hdf5"
    synth.write(str(path), demos=3, seed=2, cameras=())
    from omnid_train.dataset import SequenceDataset
    model = small_expert("state")
    ds = SequenceDataset(str(path), model.cfg)
    first = probe.first_windows(ds)
    starts = np.concatenate([[0], np.cumsum(ds.episode_lengths)])[:-1]
    assert len(first) == 3
    # padded like Diffusion Policy's sampler: the first window repeats frame 0 for its history
    assert np.all(ds.windows[first, 0] == starts)
    assert np.all(ds.windows[first, model.cfg.n_obs_steps - 1] == starts)


def test_probe_runs_on_an_expert_and_names_a_bad_object_key(tmp_path):
    path = tmp_path / "demos.hdf5"
    synth.write(str(path), demos=3, seed=3, cameras=())
    expert = tmp_path / "expert"
    save_expert(small_expert("state"), str(expert))
    out = tmp_path / "probe.json"
    r = probe.main(["--expert", str(expert), "--data", str(path), "--demos", "5", "--threads", "1",
                    "--json", str(out)])
    assert r["demos"] == 3  # only 3 exist
    assert list(r["expert_chunk"]) == ["object"]  # synth's object position key
    assert r["expert_chunk"]["object"]["nearest"] == 3
    assert json.loads(out.read_text())["demonstrated_chunk"]["object"]["median_cm"] >= 0
    with pytest.raises(ValueError, match="no_such_pos"):
        probe.probe(str(expert), str(path), objects=["no_such_pos"])
