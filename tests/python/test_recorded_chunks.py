"""The request path keeps its answers: the shipped policies, given the real omnid-sim frames in
tests/data/recorded/frames.npz, return the chunks recorded before the session-frames and
shared-preparation change (tests/python/recorded_chunks.py made them), unary and over
StreamPredict, raw and PNG images, to 1e-5 in robot units. One change was intended and the
StreamPredict entries of the five policies with a point-cloud expert were recorded again after it:
a session frame's point cloud is now subsampled once, with the seed of the call that first
prepared it, so its encoding can be reused (docs/design.md, "Sessions keep prepared frames"); the
unary entries, and the session entries of the policies without a point cloud, are the originals."""
from __future__ import annotations

import json

import numpy as np
import pytest

from omnid_testing import BUILD, Server
from recorded_chunks import RECORDED, observation, requests, run
from test_shipped_experts import shipped_config

TOLERANCE = 1e-5


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    if not (BUILD / "plugins" / "libomnid_dp_native.so").exists():
        pytest.skip("dp_native plugin not built")
    s = Server(shipped_config(tmp_path_factory.mktemp("recorded")))
    yield s
    assert s.stop() == 0


@pytest.fixture(scope="module")
def client(server):
    c = server.client()
    yield c
    c.close()


FRAMES = dict(np.load(RECORDED / "frames.npz"))
EXPECTED = json.loads((RECORDED / "chunks.json").read_text())


@pytest.mark.parametrize("req", requests(FRAMES), ids=lambda r: r["name"])
def test_the_same_request_gets_the_recorded_chunk(client, req):
    got = run(client, FRAMES, req)
    want = EXPECTED[req["name"]]
    assert len(got) == len(want)
    for k, (g, w) in enumerate(zip(got, want)):
        err = float(np.max(np.abs(np.asarray(g) - np.asarray(w))))
        assert err <= TOLERANCE, f"{req['name']} chunk {k}: max |diff| {err:.3g}"


def test_a_session_decodes_each_view_of_each_frame_once(server, client):
    """lift_gated reads front, side and wrist through four consumers (RGB expert, point-cloud
    expert, learned gate, sensor-health gate); each call of a session decodes only its newest
    frame's images, once each: 5 frames x 3 views x (rgb, depth), and a unary call its two frames."""
    obs = [dict(proprio=o["proprio"], views={c: {k: v for k, v in view.items() if k != "mask"}
                                              for c, view in o["views"].items()})
           for o in (observation(FRAMES, i) for i in range(5))]
    before = server.metric("omnid_preprocess_total", op="decoded")
    with client.session("lift_gated", robot_id="decode-count", episode_id="e") as s:
        for k, o in enumerate(obs):
            s.predict(o, seed=k)
    assert server.metric("omnid_preprocess_total", op="decoded") - before == 5 * 3 * 2
    before = server.metric("omnid_preprocess_total", op="decoded")
    client.predict("lift_gated", obs[:2], seed=1)
    assert server.metric("omnid_preprocess_total", op="decoded") - before == 2 * 3 * 2


def test_frames_observed_ahead_are_encoded_then_and_give_the_same_chunks(server, client):
    """lift_dit_cm_gated (two experts that encode per frame): a session that sends each chunk's
    older frame ahead (observe_only, with the seed of the request that reads it) gets the chunks
    of one that sends both frames with the request, and each request then finds its older frame
    encoded already (a frame-cache hit per expert); an observe-only call gets no chunk, and on a
    unary Predict it is refused naming the field."""
    import grpc

    obs = [dict(proprio=o["proprio"], views={c: {k: v for k, v in view.items() if k != "mask"}
                                              for c, view in o["views"].items()})
           for o in (observation(FRAMES, i) for i in range(4))]
    policy = "lift_dit_cm_gated"

    def hits():
        return server.metric("omnid_frame_cache_total", result="hit")

    before = hits()
    with client.session(policy, robot_id="ahead-plain", episode_id="e") as s:
        plain = [s.predict([obs[k], obs[k + 1]], seed=k).actions for k in (0, 2)]
    assert hits() - before == 0  # every frame is new to the request that carries it
    before = hits()
    with client.session(policy, robot_id="ahead", episode_id="e") as s:
        ahead = []
        for k in (0, 2):
            s.observe(obs[k], seed=k)
            ahead.append(s.predict(obs[k + 1], seed=k).actions)
    # each request finds its older frame encoded (two requests x two per-frame experts), and the
    # second observe-only call the frame before its own (its history is frames 1 and 2)
    assert hits() - before == 2 * 2 + 2
    for p, a in zip(plain, ahead):
        np.testing.assert_allclose(a, p, rtol=0, atol=TOLERANCE)
    from omnid_client.client import _request
    first, second = _request(policy, obs[0], episode_id="raw", seed=0), _request(policy, obs[1], episode_id="raw", seed=0)
    first.observe_only = True
    answers = list(client.stub.StreamPredict(iter([first, second]), timeout=30))
    assert [(a.horizon, len(a.actions)) for a in answers] == [(0, 0), (16, 16 * 4)]
    np.testing.assert_allclose(answers[1].actions, np.ravel(plain[0]), rtol=0, atol=TOLERANCE)
    with pytest.raises(grpc.RpcError) as e:
        client.predict_request(first)
    assert e.value.code() == grpc.StatusCode.INVALID_ARGUMENT and "observe_only" in e.value.details()
