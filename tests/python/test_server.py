"""Integration tests against the real omnid-server binary, through the Python and C++ clients."""
from __future__ import annotations

import json
import math
import subprocess
import threading
import time

import numpy as np
import pytest

from omnid_testing import BIN, BUILD, DATA, Server, require_binary, write_config

grpc = pytest.importorskip("grpc")

MEAN_A = np.array([-0.6, 0.2])
MEAN_B = np.array([0.4, -0.4])
STD = 0.05
POLICIES = ["gab.yaml", "gcam.yaml", "faulty.yaml", "slow.yaml", "gv.yaml", "gs.yaml"]


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    cfg = write_config(tmp_path_factory.mktemp("server"), POLICIES,
                       extra="limits: {max_request_bytes: 600000, max_views: 4}\n")
    s = Server(cfg)
    yield s
    assert s.stop() == 0, s.output()


@pytest.fixture(scope="module")
def client(server):
    c = server.client()
    yield c
    c.close()


def state_obs(p0: float = 0.0, n: int = 2):
    return [dict(proprio=np.array([p0, 0, 0, 0], np.float32))] * n


def camera_obs(encoding=None):
    rgb = np.full((84, 84, 3), 120, np.uint8)
    depth = np.full((84, 84), 0.8, np.float32)
    view = dict(rgb=rgb, depth=depth, intrinsics=[80, 80, 41.5, 41.5], extrinsics=np.eye(4))
    return [dict(proprio=np.zeros(4, np.float32), views={"front": view})] * 2


# --- discovery -------------------------------------------------------------------------------

def test_health_is_serving_once_policies_loaded(client):
    assert client.health() == "SERVING"
    assert client.health("omnid.v1.PolicyService") == "SERVING"


def test_lists_every_configured_policy(client):
    assert sorted(client.list_policies()) == ["faulty", "gab", "gcam", "gs", "gv", "slow"]


def test_describe_reports_shapes_defaults_and_sampler(client):
    d = client.describe("gab")
    assert d["action_dim"] == 2 and d["horizon"] == 8 and d["n_obs_steps"] == 2
    assert d["n_action_steps"] == 4 and abs(d["dt"] - 0.1) < 1e-6
    assert d["default_weights"] == {"ga": 0.5, "gb": 0.5}
    assert set(d["profiles"]) == {"a_only", "mostly_b"}
    assert d["sampler"]["kind"] == "ddim" and d["sampler"]["steps"] == 10
    assert d["prediction_type"] == "epsilon" and d["num_train_timesteps"] == 100
    assert [e["modality"] for e in d["experts"]] == ["state", "state"]
    cam = client.describe("gcam")
    assert cam["cameras"][0]["name"] == "front" and cam["cameras"][0]["width"] == 84


def test_describe_unknown_policy_is_not_found(client):
    with pytest.raises(grpc.RpcError) as e:
        client.describe("nope")
    assert e.value.code() == grpc.StatusCode.NOT_FOUND


# --- composition -----------------------------------------------------------------------------

@pytest.mark.parametrize("w", [0.0, 0.25, 0.7, 1.0])
def test_convex_composition_of_gaussians_has_the_mixed_mean(client, w):
    chunks = np.stack([client.predict("gab", state_obs(), weights={"ga": w, "gb": 1 - w}, seed=s).actions
                       for s in range(40)])
    assert chunks.shape == (40, 8, 2)
    mean = chunks.mean(axis=(0, 1))
    # 320 samples per dimension: standard error 0.05 / sqrt(320) = 0.003.
    np.testing.assert_allclose(mean, w * MEAN_A + (1 - w) * MEAN_B, atol=0.015)


@pytest.mark.parametrize("policy", ["gv", "gs"])
def test_v_prediction_and_sample_prediction_experts_sample_their_gaussian(client, policy):
    # gv: v_prediction with DDIM; gs: sample prediction with DDPM over all 100 steps.
    chunks = np.stack([client.predict(policy, state_obs(), seed=s).actions for s in range(30)])
    np.testing.assert_allclose(chunks.mean(axis=(0, 1)), MEAN_A, atol=0.015)
    if policy == "gs":  # DDPM over every train step samples the expert's spread; few-step DDIM shrinks it
        assert abs(chunks.std(axis=(0, 1)).mean() - STD) < 0.01


def test_linear_composition_extrapolates(client):
    chunks = np.stack([client.predict("gab", state_obs(), weights={"ga": 1.2, "gb": -0.2}, composition="linear",
                                      seed=s).actions for s in range(30)])
    np.testing.assert_allclose(chunks.mean(axis=(0, 1)), 1.2 * MEAN_A - 0.2 * MEAN_B, atol=0.02)


def test_same_request_and_seed_give_the_same_chunk(client):
    a = client.predict("gab", state_obs(), seed=123)
    b = client.predict("gab", state_obs(), seed=123)
    c = client.predict("gab", state_obs(), seed=124)
    assert a.seed == 123
    np.testing.assert_array_equal(a.actions, b.actions)
    assert not np.array_equal(a.actions, c.actions)


def test_an_unseeded_request_reports_a_seed_that_reproduces_it(client):
    a = client.predict("gab", state_obs())
    b = client.predict("gab", state_obs(), seed=a.seed)
    np.testing.assert_array_equal(a.actions, b.actions)


def test_weight_resolution_order_and_reported_weights(client):
    r = client.predict("gab", state_obs(), seed=1)
    assert r.weight_source == "default" and r.applied_weights == {"ga": 0.5, "gb": 0.5}
    r = client.predict("gab", state_obs(), profile="mostly_b", seed=1)
    assert r.weight_source == "profile" and r.applied_weights == {"ga": 0.25, "gb": 0.75}
    r = client.predict("gab", state_obs(), profile="mostly_b", weights={"ga": 3, "gb": 1}, seed=1)
    assert r.weight_source == "request" and r.applied_weights == {"ga": 0.75, "gb": 0.25}
    assert r.experiment == "" and r.arm == ""
    assert r.n_action_steps == 4 and set(r.timings) == {"queue", "preprocess", "encode", "denoise", "total"}
    assert r.timings["total"] >= r.timings["denoise"] > 0


def test_sampler_override(client):
    a = client.predict("gab", state_obs(), seed=5, sampler=dict(kind="ddim", steps=5))
    b = client.predict("gab", state_obs(), seed=5, sampler=dict(kind="ddpm", steps=50))
    c = client.predict("gab", state_obs(), seed=5)
    assert not np.array_equal(a.actions, c.actions) and not np.array_equal(b.actions, c.actions)


def test_expert_with_missing_modality_is_dropped_and_others_renormalized(client):
    r = client.predict("gcam", state_obs(), seed=1)
    assert r.skipped_experts == ["gcam"]
    assert r.applied_weights == {"ga": 1.0, "gcam": 0.0}
    full = client.predict("gcam", camera_obs(), seed=1)
    assert full.skipped_experts == [] and full.applied_weights == {"ga": 0.5, "gcam": 0.5}


@pytest.mark.parametrize("encoding", ["png", None])
def test_png_and_raw_images_and_depth_are_accepted(client, encoding):
    r = client.predict("gcam", camera_obs(encoding), seed=1, image_encoding=encoding)
    assert r.skipped_experts == []


# --- bad input -------------------------------------------------------------------------------

def _request(client, **kw):
    from omnid_client.client import _request

    return _request("gab", state_obs(), **kw)


def _bad_requests():
    from omnid.v1 import policy_pb2 as pb
    from omnid_client.client import _request

    def base(policy="gcam"):
        return _request(policy, camera_obs(), seed=1)

    cases = {}
    r = base()
    r.observations[1].views["front"].rgb.data = b"\x00" * 10
    cases["size"] = (r, 'observations[1].views["front"].rgb.data: RGB8 84x84 needs 21168 bytes, got 10')
    r = base()
    r.observations[0].views["front"].rgb.data = b"\x00" * (84 * 84 * 4)
    cases["channels"] = (r, "4 channels? RGB8 needs 3")
    r = base()
    r.observations[0].views["front"].rgb.encoding = pb.IMAGE_ENCODING_UNSPECIFIED
    cases["encoding"] = (r, 'observations[0].views["front"].rgb.encoding: expected RGB8, PNG or JPEG')
    r = base()
    r.observations[0].views["front"].depth.width = 64
    cases["depth_size"] = (r, 'observations[0].views["front"].depth.data: FLOAT32_M 64x84 needs')
    r = base()
    r.observations[1].proprio[2] = float("nan")
    cases["nan"] = (r, "observations[1].proprio: non-finite value")
    r = base()
    r.observations[1].views["front"].intrinsics.fx = float("inf")
    cases["inf"] = (r, 'observations[1].views["front"].intrinsics: non-finite value')
    r = base()
    del r.observations[0].proprio[:]
    r.observations[0].proprio.extend([1.0, 2.0, 3.0])
    cases["proprio_length"] = (r, "observations[0].proprio: expected 4 values, got 3")
    r = base()
    for name in ["a", "b", "c", "d"]:
        r.observations[0].views[name].CopyFrom(r.observations[0].views["front"])
    cases["too_many_views"] = (r, "observations[0].views: 5 views exceed limits.max_views (4)")
    r = base()
    del r.observations[0]
    cases["history_length"] = (r, "observations: expected at least 2 (n_obs_steps), got 1")
    r = base()
    r = base("gab")
    r.weights["ga"] = -0.5
    r.weights["gb"] = 1.5
    cases["negative_weight"] = (r, 'weights["ga"]: negative weight')
    r = base("gab")
    r.weights["ga"] = 0
    r.weights["gb"] = 0
    cases["zero_weights"] = (r, "weights: all weights are zero")
    r = base("gab")
    r.weights["gz"] = 1
    cases["unknown_expert"] = (r, "weights[\"gz\"]: policy 'gab' has no expert 'gz' (experts: ga, gb)")
    r = base("gab")
    r.profile = "nope"
    cases["unknown_profile"] = (r, "profile: policy 'gab' has no profile 'nope'")
    r = base("gab")
    r.sampler.kind = "euler"
    cases["sampler_kind"] = (r, 'sampler.kind: expected "ddpm" or "ddim", got "euler"')
    r = base("gab")
    r.sampler.steps = 500
    cases["sampler_steps"] = (r, "sampler.steps: expected 1..100")
    return cases


BAD = sorted(_bad_requests().keys()) if (BUILD / "python").exists() else []


@pytest.mark.parametrize("case", BAD)
def test_malformed_request_is_invalid_argument_naming_the_field(client, case):
    req, message = _bad_requests()[case]
    with pytest.raises(grpc.RpcError) as e:
        client.predict_request(req)
    assert e.value.code() == grpc.StatusCode.INVALID_ARGUMENT, e.value.details()
    assert message in e.value.details()


def test_oversized_request_is_refused_by_the_transport(client):
    # limits.max_request_bytes is the transport's message limit: the request is refused before it
    # is buffered whole, and the server goes on serving.
    req = _bad_requests()["nan"][0]
    big = req.observations[0].views["front"]
    big.rgb.width, big.rgb.height, big.rgb.data = 500, 500, b"\x01" * (500 * 500 * 3)
    big.ClearField("depth")
    with pytest.raises(grpc.RpcError) as e:
        client.predict_request(req)
    assert e.value.code() == grpc.StatusCode.RESOURCE_EXHAUSTED, e.value.details()
    assert "larger than max" in e.value.details() and "600000" in e.value.details()
    assert client.health() == "SERVING"


def test_unknown_policy_is_not_found(client):
    with pytest.raises(grpc.RpcError) as e:
        client.predict("nope", state_obs())
    assert e.value.code() == grpc.StatusCode.NOT_FOUND
    assert "no policy named 'nope'" in e.value.details()


def test_the_server_keeps_serving_after_bad_input(client):
    assert client.predict("gab", state_obs(), seed=1).actions.shape == (8, 2)


# --- plugins that fail ----------------------------------------------------------------------

def test_plugin_predict_error_is_internal_with_its_message_and_server_keeps_serving(client):
    with pytest.raises(grpc.RpcError) as e:
        client.predict("faulty", state_obs(13.0), seed=1)
    assert e.value.code() == grpc.StatusCode.INTERNAL
    assert "expert 'faulty' predict failed: faulty: predict trigger hit" in e.value.details()
    with pytest.raises(grpc.RpcError) as e:
        client.predict("faulty", state_obs(7.0), seed=1)
    assert e.value.code() == grpc.StatusCode.INTERNAL
    assert "encode failed: faulty: encode trigger hit" in e.value.details()
    assert client.predict("faulty", state_obs(0.0), seed=1).actions.shape == (8, 2)
    assert client.health() == "SERVING"


# --- deadlines and cancellation -------------------------------------------------------------

def _slow_calls(server) -> float:
    return server.metric("omnid_expert_calls_total", expert="slow", call="predict")


def test_deadline_is_honoured_and_the_work_stops(server, client):
    before = _slow_calls(server)
    t0 = time.time()
    with pytest.raises(grpc.RpcError) as e:
        client.predict("slow", state_obs(), seed=1, timeout=0.15)  # 10 steps x 40 ms needed
    assert e.value.code() == grpc.StatusCode.DEADLINE_EXCEEDED
    assert time.time() - t0 < 1.0
    time.sleep(0.8)
    steps = _slow_calls(server) - before
    assert 1 <= steps < 10, steps


def test_a_cancelled_call_stops_its_work(server, client):
    from omnid_client.client import _request

    before = _slow_calls(server)
    fut = client.stub.Predict.future(_request("slow", state_obs(), seed=1), timeout=10)
    time.sleep(0.15)
    fut.cancel()
    time.sleep(0.8)
    steps = _slow_calls(server) - before
    assert 1 <= steps < 10, steps
    assert server.metric("omnid_requests_total", policy="slow", code="CANCELLED") >= 1


# --- streams ---------------------------------------------------------------------------------

def test_stream_session_keeps_the_robots_history(client):
    # The faulty expert's condition is proprio[0] of the *oldest* observation; 7 fails encode.
    with client.session("faulty", robot_id="r1", episode_id="e1", seed=3) as s:
        assert s.predict(dict(proprio=[5, 0, 0, 0])).actions.shape == (8, 2)  # history [5, 5]
        assert s.predict(dict(proprio=[7, 0, 0, 0])).actions.shape == (8, 2)  # history [5, 7]
        with pytest.raises(grpc.RpcError) as e:
            s.predict(dict(proprio=[8, 0, 0, 0]))  # history [7, 8]: the server remembered 7
        assert "encode trigger hit" in e.value.details()


def test_a_new_episode_starts_a_fresh_history(client):
    with client.session("faulty", robot_id="r2", episode_id="e1") as s:
        s.predict(dict(proprio=[5, 0, 0, 0]))
        s.predict(dict(proprio=[7, 0, 0, 0]))
        r = s.predict(dict(proprio=[8, 0, 0, 0]), episode_id="e2")  # history [8, 8]
        assert r.actions.shape == (8, 2)


def test_stream_results_match_unary_for_the_same_history_and_seed(client):
    with client.session("gab", robot_id="r3", episode_id="e", seed=9) as s:
        s.predict(dict(proprio=[0.1, 0, 0, 0]))
        streamed = s.predict(dict(proprio=[0.2, 0, 0, 0]))
    unary = client.predict("gab", [dict(proprio=[0.1, 0, 0, 0]), dict(proprio=[0.2, 0, 0, 0])], seed=9)
    np.testing.assert_array_equal(streamed.actions, unary.actions)


# --- metrics, reflection, symbols -----------------------------------------------------------

def test_metrics_exposes_requests_latency_expert_calls_and_gauges(server, client):
    client.predict("gab", state_obs(), seed=1)
    text = server.metrics()
    assert 'omnid_requests_total{code="OK",policy="gab"}' in text
    for phase in ["total", "queue", "encode", "denoise"]:
        assert 'omnid_request_latency_seconds_bucket{phase="%s",policy="gab"' % phase in text
    assert 'omnid_expert_calls_total{call="predict",expert="ga",policy="gab"}' in text
    assert "omnid_expert_batch_size_bucket" in text
    assert "omnid_inflight_requests 0" in text
    assert server.metric("omnid_policies_loaded") == len(POLICIES)


def test_server_reflection_lists_the_service(server):
    channel = grpc.insecure_channel(server.address)
    call = channel.stream_stream("/grpc.reflection.v1alpha.ServerReflection/ServerReflectionInfo",
                                 request_serializer=lambda b: b, response_deserializer=lambda b: b)
    # ServerReflectionRequest{list_services: "*"}: field 7, length-delimited.
    responses = list(call(iter([b"\x3a\x01*"]), timeout=5))
    assert b"omnid.v1.PolicyService" in responses[0]
    assert b"grpc.health.v1.Health" in responses[0]
    channel.close()


def test_a_plugin_exports_only_its_entry_symbol():
    lib = BUILD / "plugins" / "libomnid_gaussian.so"
    if not lib.exists():
        pytest.skip("gaussian plugin not built")
    out = subprocess.run(["nm", "-D", "--defined-only", str(lib)], capture_output=True, text=True, check=True).stdout
    names = [line.split()[-1] for line in out.splitlines() if line.strip()]
    assert names == ["omnid_plugin_entry"], names


# --- the C++ client --------------------------------------------------------------------------

def _cli(server, *args):
    return subprocess.run([str(require_binary("omnid-cli")), "--server", server.address] + list(args),
                          capture_output=True, text=True, timeout=60)


def test_cli_health_list_describe(server):
    assert _cli(server, "health").stdout.strip() == "SERVING"
    assert "gab" in _cli(server, "list").stdout.split()
    d = json.loads(_cli(server, "describe", "gab").stdout)
    assert d["horizon"] == 8 and d["default_weights"]["ga"] == 0.5


def test_cli_predict_composes_and_reports_weights(server, client):
    r = _cli(server, "predict", "gab", "--proprio", "0,0,0,0", "--weights", "ga=0.3,gb=0.7", "--seed", "4")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["applied_weights"] == {"ga": pytest.approx(0.3), "gb": pytest.approx(0.7)}
    same = client.predict("gab", state_obs(), weights={"ga": 0.3, "gb": 0.7}, seed=4)
    np.testing.assert_allclose(np.array(out["actions"]), same.actions, atol=1e-6)


def test_cli_predict_from_json_with_png(server, tmp_path):
    from omnid_client import encode_png

    (tmp_path / "front.png").write_bytes(encode_png(np.full((84, 84, 3), 50, np.uint8)))
    obs = {"observations": [{"proprio": [0, 0, 0, 0],
                             "views": {"front": {"rgb": "front.png", "intrinsics": [80, 80, 41.5, 41.5]}}}] * 2}
    (tmp_path / "obs.json").write_text(json.dumps(obs))
    r = _cli(server, "predict", "gcam", "--obs", str(tmp_path / "obs.json"), "--seed", "1")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["skipped_experts"] == []


def test_cli_reports_server_errors_with_their_code(server):
    r = _cli(server, "predict", "gab", "--proprio", "0,0,0")
    assert r.returncode == 1
    assert "INVALID_ARGUMENT: observations[0].proprio: expected 4 values, got 3" in r.stderr


# --- lifecycle -------------------------------------------------------------------------------

def test_sigterm_finishes_in_flight_requests_and_exits_zero(tmp_path):
    s = Server(write_config(tmp_path, ["slow.yaml"]))
    c = s.client()
    result = {}

    def call():
        try:
            result["r"] = c.predict("slow", state_obs(), seed=1, timeout=10)
        except grpc.RpcError as e:  # pragma: no cover - reported below
            result["e"] = e

    t = threading.Thread(target=call)
    t.start()
    time.sleep(0.15)  # the request is mid-denoising (10 steps x 40 ms)
    s.proc.send_signal(15)
    t.join(timeout=10)
    rc = s.proc.wait(timeout=10)
    assert "r" in result, result.get("e")
    assert result["r"].actions.shape == (8, 2)
    assert rc == 0, s.output()
    assert "draining" in s.output()
    c.close()


def test_bad_config_stops_the_server_naming_file_and_key(tmp_path):
    cfg = write_config(tmp_path, ["gab.yaml"], extra="batching: {max_batch: -3}\n")
    p = subprocess.run([str(require_binary("omnid-server")), "--config", str(cfg)], capture_output=True, text=True,
                       timeout=30)
    assert p.returncode == 2
    assert "%s: key 'batching.max_batch': expected an integer in [1, 65536], got '-3'" % cfg in p.stderr


def test_mismatched_experts_are_refused_naming_the_mismatch(tmp_path):
    cfg = write_config(tmp_path, [str(DATA / "bad" / "horizon_mismatch.yaml")])
    p = subprocess.run([str(require_binary("omnid-server")), "--config", str(cfg)], capture_output=True, text=True,
                       timeout=30)
    assert p.returncode == 1
    assert "experts 'ga' and 'gh16' disagree on horizon (8 vs 16)" in p.stderr


def test_listen_flags_override_the_file(tmp_path):
    cfg = write_config(tmp_path, ["gab.yaml"])
    import socket

    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    sock.close()
    s = Server(cfg, ["--listen", "127.0.0.1:%d" % port, "--metrics-listen", ""])
    assert s.address == "127.0.0.1:%d" % port and s.metrics_port == -1
    assert s.stop() == 0


def test_the_readme_example_plugin_holds_the_newest_position(tmp_path):
    s = Server(write_config(tmp_path, ["hold.yaml"]))
    c = s.client()
    p = np.array([0.1, -0.2, 0.3, 0.5], np.float32)
    chunks = np.stack([c.predict("hold", [dict(proprio=p)], seed=i).actions for i in range(10)])
    np.testing.assert_allclose(chunks.mean(axis=(0, 1)), p, atol=0.01)
    c.close()
    assert s.stop() == 0


def test_beyond_max_inflight_is_resource_exhausted_at_once(tmp_path):
    from omnid_client.client import _request

    s = Server(write_config(tmp_path, ["slow.yaml", "gab.yaml"], extra="limits: {max_inflight: 2}\n"))
    c = s.client()
    futures = [c.stub.Predict.future(_request("slow", state_obs(), seed=i), timeout=20) for i in range(2)]
    time.sleep(0.1)  # both are in flight (10 steps x 40 ms)
    t0 = time.time()
    with pytest.raises(grpc.RpcError) as e:
        c.predict("gab", state_obs(), seed=1)
    assert e.value.code() == grpc.StatusCode.RESOURCE_EXHAUSTED
    assert "limits.max_inflight" in e.value.details()
    assert time.time() - t0 < 0.3  # refused at once, not queued
    assert all(f.result().horizon == 8 for f in futures)
    assert c.predict("gab", state_obs(), seed=1).actions.shape == (8, 2)  # capacity is back
    c.close()
    assert s.stop() == 0
