"""Hostile but well-formed input and bounded per-robot state, against the real omnid-server."""
from __future__ import annotations

import sys
import time

import numpy as np
import pytest

from omnid_testing import REPO, Server, write_config

sys.path.insert(0, str(REPO / "bench"))
from soak import jpeg_header_only, png_header_only  # noqa: E402  (the soak sends the same bombs)

grpc = pytest.importorskip("grpc")
pb = pytest.importorskip("omnid.v1.policy_pb2")


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    extra = ("limits: {max_request_pixels: 100000, max_string_bytes: 64, max_sessions: 3, session_idle_s: 1.5}\n")
    s = Server(write_config(tmp_path_factory.mktemp("hard"), ["gab.yaml", "gcam.yaml"], extra=extra))
    yield s
    assert s.stop() == 0, s.output()


@pytest.fixture(scope="module")
def client(server):
    c = server.client()
    yield c
    c.close()


def cam_request(data: bytes, encoding, policy="gcam"):
    r = pb.PredictRequest(policy=policy, seed=1)
    for _ in range(2):
        o = r.observations.add()
        o.proprio.extend([0, 0, 0, 0])
        v = o.views["front"]
        v.rgb.encoding = encoding
        v.rgb.data = data
        v.intrinsics.fx = v.intrinsics.fy = 80
    return r


@pytest.mark.parametrize("kind", ["png", "jpeg"])
def test_a_small_file_declaring_a_huge_image_is_refused_before_decoding(server, client, kind):
    data = png_header_only(60000, 60000) if kind == "png" else jpeg_header_only(60000, 60000)
    assert len(data) < 200
    enc = pb.IMAGE_ENCODING_PNG if kind == "png" else pb.IMAGE_ENCODING_JPEG
    t0 = time.monotonic()
    with pytest.raises(grpc.RpcError) as e:
        client.predict_request(cam_request(data, enc))
    assert time.monotonic() - t0 < 1.0
    assert e.value.code() == grpc.StatusCode.INVALID_ARGUMENT
    assert "60000x60000 exceeds limits.max_image_side" in e.value.details(), e.value.details()


def test_the_request_pixel_budget_is_checked_from_the_headers(client):
    # 400 x 400 = 160000 pixels per view: within max_image_side, over max_request_pixels (100000).
    with pytest.raises(grpc.RpcError) as e:
        client.predict_request(cam_request(png_header_only(400, 400), pb.IMAGE_ENCODING_PNG))
    assert "limits.max_request_pixels (100000)" in e.value.details(), e.value.details()


@pytest.mark.parametrize("field", ["robot_id", "episode_id", "profile", "experiment", "weights", "view"])
def test_every_client_string_has_a_length_limit(client, field):
    long = "x" * 65
    r = pb.PredictRequest(policy="gab", seed=1)
    for _ in range(2):
        r.observations.add().proprio.extend([0, 0, 0, 0])
    if field == "weights":
        r.weights[long] = 1.0
    elif field == "view":
        r.observations[0].views[long].intrinsics.fx = 1
    else:
        setattr(r, field, long)
    with pytest.raises(grpc.RpcError) as e:
        client.predict_request(r)
    assert e.value.code() == grpc.StatusCode.INVALID_ARGUMENT
    assert "65 bytes exceed limits.max_string_bytes (64)" in e.value.details(), e.value.details()


def test_an_extra_tensor_shape_that_overflows_is_refused(client):
    r = pb.PredictRequest(policy="gab", seed=1)
    for _ in range(2):
        r.observations.add().proprio.extend([0, 0, 0, 0])
    r.observations[1].extra["t"].shape.extend([2 ** 62, 2 ** 62, 4])
    r.observations[1].extra["t"].values.extend([1.0])
    with pytest.raises(grpc.RpcError) as e:
        client.predict_request(r)
    assert e.value.code() == grpc.StatusCode.INVALID_ARGUMENT
    assert 'extra["t"].shape: more than limits.max_extra_values' in e.value.details(), e.value.details()


def test_sessions_are_bounded_lru_and_idle_ttl(server, client):
    state = [dict(proprio=np.zeros(4, np.float32))]
    lru0 = server.metric("omnid_state_evictions_total", what="stream_session", why="lru")
    ttl0 = server.metric("omnid_state_evictions_total", what="stream_session", why="ttl")
    sessions = [client.session("gab", robot_id=f"s{i}", episode_id="e") for i in range(3)]
    for s in sessions:
        s.predict(state[0])
    assert server.metric("omnid_state_evictions_total", what="stream_session", why="lru") == lru0
    sessions.append(client.session("gab", robot_id="s3", episode_id="e"))  # evicts s0, the least recently used
    sessions[3].predict(state[0])
    assert server.metric("omnid_state_evictions_total", what="stream_session", why="lru") - lru0 == 1
    # The evicted robot reconnects on its next call (evicting s1 in turn) and re-sends its history.
    assert sessions[0].predict(state[0]).actions.shape == (8, 2)
    assert sessions[0].reconnects == 1
    assert server.metric("omnid_state_evictions_total", what="stream_session", why="lru") - lru0 == 2
    time.sleep(3.0)  # all idle past session_idle_s
    assert server.metric("omnid_state_evictions_total", what="stream_session", why="ttl") - ttl0 >= 3
    for s in sessions:
        s.close()
    assert client.health() == "SERVING"


def rgb_request(n_obs: int):
    r = pb.PredictRequest(policy="gcam", seed=1)
    for _ in range(n_obs):
        o = r.observations.add()
        o.proprio.extend([0, 0, 0, 0])
        v = o.views["front"]
        v.rgb.encoding, v.rgb.width, v.rgb.height = pb.IMAGE_ENCODING_RGB8, 84, 84
        v.rgb.data = bytes(84 * 84 * 3)
        v.intrinsics.fx = v.intrinsics.fy = 80
    return r


def test_the_bytes_held_by_queued_requests_are_bounded(tmp_path):
    # Two 84 x 84 RGB frames (about 42 KB) fit under max_queued_bytes 50000; three (63 KB) never can.
    s = Server(write_config(tmp_path, ["gcam.yaml"], extra="limits: {max_queued_bytes: 50000}\n"))
    c = s.client()
    assert c.predict_request(rgb_request(2)).actions.shape == (8, 2)
    with pytest.raises(grpc.RpcError) as e:
        c.predict_request(rgb_request(3))
    assert e.value.code() == grpc.StatusCode.RESOURCE_EXHAUSTED
    assert "limits.max_queued_bytes (50000)" in e.value.details(), e.value.details()
    assert c.predict_request(rgb_request(2)).actions.shape == (8, 2)  # nothing stays counted
    c.close()
    assert s.stop() == 0, s.output()
