"""The request path keeps its answers: the shipped policies, given the real omnid-sim frames in
tests/data/recorded/frames.npz, return the chunks recorded before the session-frames and
shared-preparation change (tests/python/recorded_chunks.py made them), unary and over
StreamPredict, raw and PNG images, to 1e-5 in robot units."""
from __future__ import annotations

import json

import numpy as np
import pytest

from omnid_testing import BUILD, Server
from recorded_chunks import RECORDED, requests, run
from test_shipped_experts import shipped_config

TOLERANCE = 1e-5


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    if not (BUILD / "plugins" / "libomnid_dp_native.so").exists():
        pytest.skip("dp_native plugin not built")
    s = Server(shipped_config(tmp_path_factory.mktemp("recorded")))
    c = s.client()
    yield c
    c.close()
    assert s.stop() == 0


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
