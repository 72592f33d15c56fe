"""A/B experiments against the real server: sticky arms, splits, outcomes, durability, bandits."""
from __future__ import annotations

import json
import random
import signal
import subprocess

import numpy as np
import pytest

from omnid_testing import DATA, Server, require_binary, write_config

grpc = pytest.importorskip("grpc")

OBS = [dict(proprio=np.zeros(4, np.float32))] * 2


def config(tmp_path, db=None):
    return write_config(tmp_path, ["gab.yaml"],
                        extra="experiments: [%s]\noutcomes_db: %s\n" % (DATA / "experiments", db or tmp_path / "o.db"))


@pytest.fixture()
def server(tmp_path):
    s = Server(config(tmp_path))
    yield s
    s.stop()


def arm_of(c, robot, episode="e1", experiment="gab_split"):
    r = c.predict("gab", OBS, seed=1, robot_id=robot, episode_id=episode, experiment=experiment)
    assert r.experiment == experiment
    return r


def test_responses_carry_the_experiment_arm_and_its_weights(server):
    c = server.client()
    r = arm_of(c, "robot-7")
    assert r.arm in ("control", "blend") and r.weight_source == "experiment"
    expected = {"control": {"ga": 1.0, "gb": 0.0}, "blend": {"ga": 0.25, "gb": 0.75}}[r.arm]
    assert r.applied_weights == pytest.approx(expected)
    # Weights in the request come first: no arm is used.
    r2 = c.predict("gab", OBS, seed=1, robot_id="robot-7", experiment="gab_split", weights={"ga": 1})
    assert r2.weight_source == "request" and r2.arm == ""


def test_sticky_assignment_is_stable_and_survives_a_restart(tmp_path):
    s = Server(config(tmp_path))
    c = s.client()
    first = {r: arm_of(c, "robot-%d" % r, "ep-%d" % r).arm for r in range(40)}
    again = {r: arm_of(c, "robot-%d" % r, "other-episode").arm for r in range(40)}
    assert first == again
    c.close()
    assert s.stop() == 0
    s2 = Server(config(tmp_path, db=tmp_path / "fresh.db"))  # even without the store: the hash decides
    c2 = s2.client()
    assert {r: arm_of(c2, "robot-%d" % r, "x").arm for r in range(40)} == first
    c2.close()
    s2.stop()


def test_split_proportions_within_tolerance(server):
    c = server.client()
    arms = [arm_of(c, "split-robot-%d" % r).arm for r in range(600)]
    share = arms.count("blend") / len(arms)
    assert abs(share - 0.70) < 0.06, share  # 3.2 standard errors
    rep = c.get_experiment("gab_split")
    assert rep["arms"]["blend"]["traffic_share"] == pytest.approx(share)


def test_per_episode_assignment_can_change_between_episodes(server):
    c = server.client()
    arms = {arm_of(c, "one-robot", "ep-%d" % e, "gab_episode").arm for e in range(30)}
    assert arms == {"a", "b"}
    # ... but never within an episode.
    assert len({arm_of(c, "one-robot", "ep-same", "gab_episode").arm for _ in range(10)}) == 1


def test_a_repeated_report_counts_once(server):
    c = server.client()
    arm = arm_of(c, "r1", "e1").arm
    a = c.report_outcome("gab_split", robot_id="r1", episode_id="e1", success=True, reward=0.9, metrics={"t": 3.5})
    b = c.report_outcome("gab_split", robot_id="r1", episode_id="e1", success=False, reward=0.1)
    assert a == {"duplicate": False, "arm": arm} and b["duplicate"] is True
    rep = c.get_experiment("gab_split")["arms"][arm]
    assert rep["episodes"] == 1 and rep["successes"] == 1 and rep["mean_reward"] == pytest.approx(0.9)
    assert rep["latency_p50_ms"] > 0
    assert server.metric("omnid_experiment_outcomes_total", experiment="gab_split", arm=arm, outcome="success") == 1


def test_bad_reports_are_refused(server):
    c = server.client()
    arm_of(c, "r1", "e1")
    with pytest.raises(grpc.RpcError) as e:
        c.report_outcome("nope", robot_id="r1", episode_id="e1", success=True)
    assert e.value.code() == grpc.StatusCode.NOT_FOUND
    with pytest.raises(grpc.RpcError) as e:
        c.report_outcome("gab_split", robot_id="r1", episode_id="e1", success=True, reward=1.5)
    assert e.value.code() == grpc.StatusCode.INVALID_ARGUMENT and "reward" in e.value.details()
    with pytest.raises(grpc.RpcError) as e:
        c.predict("gab", OBS, robot_id="r1", experiment="nope")
    assert e.value.code() == grpc.StatusCode.NOT_FOUND


def test_an_acknowledged_report_survives_sigkill(tmp_path):
    s = Server(config(tmp_path))
    c = s.client()
    arm = arm_of(c, "k1", "ek").arm
    c.report_outcome("gab_split", robot_id="k1", episode_id="ek", success=True, reward=1.0)
    s.proc.send_signal(signal.SIGKILL)
    s.proc.wait(timeout=10)
    c.close()
    s2 = Server(config(tmp_path))
    c2 = s2.client()
    rep = c2.get_experiment("gab_split")["arms"][arm]
    assert rep["episodes"] == 1 and rep["successes"] == 1
    # The restored episode is still known: a repeat is a duplicate.
    assert c2.report_outcome("gab_split", robot_id="k1", episode_id="ek", success=True)["duplicate"] is True
    c2.close()
    s2.stop()


def test_thompson_bandit_moves_new_episodes_to_the_better_arm(tmp_path):
    s = Server(config(tmp_path))
    c = s.client()
    env = random.Random(0)
    rate = {"worse": 0.2, "better": 0.8}
    late = []
    for i in range(160):
        robot, episode = "b%d" % (i % 16), "ep%d" % i
        arm = arm_of(c, robot, episode, "gab_bandit").arm
        assert arm_of(c, robot, episode, "gab_bandit").arm == arm  # never changes mid-episode
        c.report_outcome("gab_bandit", robot_id=robot, episode_id=episode, success=env.random() < rate[arm])
        if i >= 80:
            late.append(arm)
    assert late.count("better") / len(late) > 0.75, late.count("better")
    rep = c.get_experiment("gab_bandit")
    assert rep["mode"] == "thompson"
    assert rep["arms"]["better"]["traffic_share"] > rep["arms"]["worse"]["traffic_share"]
    assert rep["arms"]["better"]["p_value_vs_control"] < 0.05
    # After a restart the posterior is rebuilt from the store: new episodes still favour 'better'.
    c.close()
    assert s.stop() == 0
    s2 = Server(config(tmp_path))
    c2 = s2.client()
    after = [arm_of(c2, "n%d" % i, "new", "gab_bandit").arm for i in range(40)]
    assert after.count("better") / 40 > 0.75
    c2.close()
    s2.stop()


def test_cli_prints_the_experiment_report(server):
    c = server.client()
    arm_of(c, "cli-robot")
    c.report_outcome("gab_split", robot_id="cli-robot", episode_id="e1", success=True)
    out = subprocess.run([str(require_binary("omnid-cli")), "--server", server.address, "experiment", "gab_split"],
                         capture_output=True, text=True, timeout=30)
    assert out.returncode == 0, out.stderr
    rep = json.loads(out.stdout)
    assert rep["control_arm"] == "control" and {a["name"] for a in rep["arms"]} == {"control", "blend"}


def test_an_invalid_request_is_assigned_no_arm(server):
    """The arm is assigned only after the request validated: a refused request neither counts as
    experiment traffic nor fixes an episode's arm."""
    c = server.client()
    before = server.metric("omnid_experiment_requests_total", experiment="gab_episode")
    bad = [dict(proprio=np.array([np.nan, 0, 0, 0], np.float32))] * 2
    with pytest.raises(grpc.RpcError) as e:
        c.predict("gab", bad, seed=1, robot_id="robot-bad", episode_id="e1", experiment="gab_episode")
    assert e.value.code() == grpc.StatusCode.INVALID_ARGUMENT
    assert server.metric("omnid_experiment_requests_total", experiment="gab_episode") == before
    arm_of(c, "robot-bad", experiment="gab_episode")
    assert server.metric("omnid_experiment_requests_total", experiment="gab_episode") == before + 1
