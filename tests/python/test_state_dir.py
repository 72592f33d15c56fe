"""Where a server keeps experiment outcomes: $OMNID_STATE_DIR/outcomes.sqlite when the variable is
set, the file --outcomes names (over both), in memory when neither is given; the banner says which,
and a report survives a restart only when a file holds it."""
from __future__ import annotations

import sqlite3

import numpy as np
import pytest

from omnid_testing import DATA, Server, write_config

pytest.importorskip("grpc")


def config(tmp_path):
    return write_config(tmp_path / "cfg", ["gab.yaml"],
                        extra=f"experiments: [{DATA / 'sim_experiments'}]\n")


def report(server, episode):
    c = server.client()
    obs = [dict(proprio=np.zeros(4, np.float32))] * 2
    c.predict("gab", obs, seed=1, robot_id="r1", episode_id=episode, experiment="gab_ab")
    c.report_outcome("gab_ab", robot_id="r1", episode_id=episode, success=True)
    return c.get_experiment("gab_ab")


def outcomes_in(path):
    with sqlite3.connect(path) as db:
        return db.execute("select count(*) from outcomes").fetchone()[0]


def test_state_dir_holds_outcomes_across_a_restart(tmp_path, monkeypatch):
    state = tmp_path / "state" / "omnid"  # created by the server
    monkeypatch.setenv("OMNID_STATE_DIR", str(state))
    s = Server(config(tmp_path))
    try:
        assert f"experiment outcomes in {state / 'outcomes.sqlite'}" in s.output()
        report(s, "e1")
    finally:
        assert s.stop() == 0, s.output()
    assert outcomes_in(state / "outcomes.sqlite") == 1
    s = Server(config(tmp_path))
    try:
        report(s, "e2")
    finally:
        assert s.stop() == 0, s.output()
    assert outcomes_in(state / "outcomes.sqlite") == 2


def test_outcomes_flag_wins_over_the_state_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("OMNID_STATE_DIR", str(tmp_path / "unused"))
    db = tmp_path / "mine.sqlite"
    s = Server(config(tmp_path), args=["--outcomes", str(db)])
    try:
        assert f"experiment outcomes in {db}" in s.output()
        report(s, "e1")
    finally:
        assert s.stop() == 0, s.output()
    assert outcomes_in(db) == 1
    assert not (tmp_path / "unused").exists()


def test_without_either_outcomes_stay_in_memory_and_the_banner_says_so(tmp_path, monkeypatch):
    monkeypatch.delenv("OMNID_STATE_DIR", raising=False)
    s = Server(config(tmp_path))
    try:
        assert "experiment outcomes are kept in memory only" in s.output()
        report(s, "e1")
    finally:
        assert s.stop() == 0, s.output()
    assert not list((tmp_path / "cfg").glob("*.sqlite*"))
