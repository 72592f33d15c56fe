"""The sensor-health gate on the real server: degraded sensors lose their experts' weight."""
from __future__ import annotations

import time

import numpy as np
import pytest

from omnid_testing import Server, write_config

grpc = pytest.importorskip("grpc")
BASE = {"ga": 0.2, "gcam": 0.4, "gdep": 0.4}


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    s = Server(write_config(tmp_path_factory.mktemp("gate"), ["health.yaml"]))
    c = s.client()
    yield c
    c.close()
    assert s.stop() == 0


def textured(seed):
    rng = np.random.default_rng(seed)
    return rng.integers(40, 215, size=(84, 84, 3), dtype=np.uint8)


def obs(rgb, depth):
    view = dict(rgb=rgb, depth=depth, intrinsics=[80, 80, 41.5, 41.5])
    return [dict(proprio=np.zeros(4, np.float32), views={"front": view})] * 2


PLANE = np.full((84, 84), 0.8, np.float32)


def weights(client, o, robot="", **kw):
    r = client.predict("health", o, seed=1, robot_id=robot, **kw)
    return r.weight_source, r.applied_weights


def test_healthy_sensors_keep_the_base_weights(client):
    source, w = weights(client, obs(textured(0), PLANE))
    assert source == "gate"
    assert w == pytest.approx(BASE, abs=1e-5)


def test_blank_depth_moves_the_depth_experts_weight_to_the_others(client):
    _, w = weights(client, obs(textured(1), np.zeros((84, 84), np.float32)))
    assert w["gdep"] == pytest.approx(0.0, abs=1e-6)
    assert w["ga"] == pytest.approx(0.2 / 0.6) and w["gcam"] == pytest.approx(0.4 / 0.6)


def test_noisy_depth_loses_weight_smoothly(client):
    rng = np.random.default_rng(2)
    mild = PLANE + rng.normal(0, 0.006, PLANE.shape).astype(np.float32)
    heavy = PLANE + rng.normal(0, 0.03, PLANE.shape).astype(np.float32)
    _, w_mild = weights(client, obs(textured(2), mild))
    _, w_heavy = weights(client, obs(textured(2), heavy))
    assert 0.0 < w_mild["gdep"] < BASE["gdep"]
    assert w_heavy["gdep"] < w_mild["gdep"]


@pytest.mark.parametrize("value", [1, 254])
def test_a_dark_or_blown_out_camera_loses_its_rgb_expert(client, value):
    _, w = weights(client, obs(np.full((84, 84, 3), value, np.uint8), PLANE))
    assert w["gcam"] == pytest.approx(0.0, abs=1e-6)
    assert w["gdep"] > BASE["gdep"]


def test_a_flat_blurred_image_loses_its_rgb_expert(client):
    _, w = weights(client, obs(np.full((84, 84, 3), 128, np.uint8), PLANE))
    assert w["gcam"] == pytest.approx(0.0, abs=1e-6)


def test_a_frozen_stream_is_caught_on_the_robots_session(client):
    frame = textured(3)
    seen = [weights(client, obs(frame, PLANE), robot="frozen-robot")[1]["gcam"] for _ in range(4)]
    assert seen[0] > 0 and seen[1] > 0 and seen[2] == pytest.approx(0.0, abs=1e-6)
    # Fresh frames on another robot are fine.
    fresh = [weights(client, obs(textured(10 + i), PLANE), robot="live-robot")[1]["gcam"] for i in range(4)]
    assert min(fresh) > 0


def test_the_gates_stream_memory_is_bounded(tmp_path):
    # max_streams 2: a third robot evicts the least recently used stream, whose count starts over.
    s = Server(write_config(tmp_path, ["health_small.yaml"]))
    c = s.client()
    frame = textured(5)
    lru = lambda: s.metric("omnid_state_evictions_total", what="gate_stream", why="lru")  # noqa: E731

    def gcam(robot, f):
        return c.predict("health_small", obs(f, PLANE), seed=1, robot_id=robot).applied_weights["gcam"]

    assert gcam("a", frame) > 0 and gcam("a", frame) > 0  # repeats: 0, 1
    assert gcam("a", frame) == pytest.approx(0.0, abs=1e-6)  # repeats 2: frozen
    gcam("b", textured(6))
    assert lru() == 0
    gcam("c", textured(7))  # evicts a
    assert lru() == 1
    assert gcam("a", frame) > 0  # a's stream was forgotten: counting again from 0
    assert lru() == 2  # (and a evicted b)
    c.close()
    assert s.stop() == 0


def test_the_servers_limits_bound_the_gates_streams(tmp_path):
    """Without max_streams in gate.yaml, server.yaml's limits.max_sessions (robots) times the gate's
    cameras bounds the streams, and limits.session_idle_s forgets idle ones."""
    s = Server(write_config(tmp_path, ["health.yaml"], extra="limits: {max_sessions: 1, session_idle_s: 1.0}\n"))
    c = s.client()
    ev = lambda why: s.metric("omnid_state_evictions_total", what="gate_stream", why=why)  # noqa: E731
    w = lambda robot: c.predict("health", obs(textured(1), PLANE), seed=1, robot_id=robot)  # noqa: E731
    w("a")
    w("b")  # one robot x one camera: b evicts a
    assert ev("lru") == 1 and ev("ttl") == 0
    time.sleep(1.5)
    w("c")  # b idle past session_idle_s: gone for that, not for room
    assert ev("ttl") == 1 and ev("lru") == 1
    c.close()
    assert s.stop() == 0


def test_request_weights_come_before_the_gate(client):
    source, w = weights(client, obs(textured(4), np.zeros((84, 84), np.float32)), weights={"gdep": 1.0})
    assert source == "request" and w["gdep"] == 1.0
