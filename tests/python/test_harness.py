"""omnid_train.harness, which train.py and gate.py share: the RNG streams survive a checkpoint, the
log is trimmed back to the checkpoint on resume, a session stops at its limit, and a resumed run
gets back every argument but those a later session may change."""
import argparse
import random
import sys
import time

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from omnid_testing import REPO  # noqa: E402

sys.path.insert(0, str(REPO / "training"))
from omnid_train import harness  # noqa: E402
from omnid_train.train import RESUMABLE_CHANGES  # noqa: E402


def draws(r: harness.Rngs):
    return (torch.randn(3, generator=r.gen).tolist(), r.np.integers(0, 1000, 3).tolist(),
            torch.rand(2).tolist(), random.random())


def test_every_stream_continues_after_a_restore(tmp_path):
    harness.seed_everything(3)
    r = harness.Rngs(3)
    draws(r)
    harness.save_checkpoint(str(tmp_path / "c.pt"), {"rng": r.state()})
    expected = draws(r)
    harness.seed_everything(99)  # a new process: other global states
    fresh = harness.Rngs(99)
    fresh.restore(harness.load_checkpoint(str(tmp_path / "c.pt"))["rng"])
    assert draws(fresh) == expected


def test_the_log_is_trimmed_to_the_checkpoint_and_a_fresh_log_replaces_an_old_one(tmp_path):
    path = str(tmp_path / "log.csv")
    log = harness.CsvLog(path, ["step", "loss"], None)
    for s in range(1, 6):
        log.row([s, 0.1 * s])
    log.close()
    log = harness.CsvLog(path, ["step", "loss"], 3)  # resumed from step 3
    log.row([4, 9.0])
    log.close()
    assert [line.split(",")[0] for line in open(path).read().split()] == ["step", "1", "2", "3", "4"]
    harness.CsvLog(path, ["step", "loss"], None).close()
    assert open(path).read().split() == ["step,loss"]


def test_a_session_runs_to_its_stop_and_ends_early_past_its_limit():
    s = harness.Session(total=10, start=2, stop=6)
    assert list(s) == [3, 4, 5, 6] and not s.timed_out and s.step == 6
    late = harness.Session(total=10, time_limit_min=1e-3, since=time.time() - 1.0)
    assert list(late) == [] and late.timed_out


def test_resume_restores_every_argument_but_the_sessions_own():
    first = argparse.Namespace(pad_after=15, max_demos=40, color_jitter="0.1,0.1,0.1,0", steps=600, threads=2,
                               time_limit_min=600.0, data="old.hdf5")
    later = argparse.Namespace(pad_after=0, max_demos=None, color_jitter="", steps=900, threads=1,
                               time_limit_min=0.0, data="moved.hdf5")
    harness.restore_args(later, vars(first), RESUMABLE_CHANGES)
    assert (later.pad_after, later.max_demos, later.color_jitter) == (15, 40, "0.1,0.1,0.1,0")
    assert (later.steps, later.threads, later.time_limit_min, later.data) == (900, 1, 0.0, "moved.hdf5")
