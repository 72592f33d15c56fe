"""Real-time chunking against the real server (docs/realtime.md): a request's prefix conditions its
chunk for every family and for a composed policy (rtc through the experts' vjp, gradient-free
inpainting, bid), in unary calls and in the session form; bad prefixes are INVALID_ARGUMENT naming
the field; omnid-sim's fixed-latency rollouts are deterministic at any --parallel."""
from __future__ import annotations

import json
import shutil
import subprocess

import numpy as np
import pytest

from omnid_testing import DATA, REPO, Server, require_binary, write_config

grpc = pytest.importorskip("grpc")

FAMILIES = {  # sampler kind, steps, method: enough steps that the guidance can act late
    "ddpm": ("ddim", 20, ""),
    "edm": ("edm", 10, "heun"),
    "flow": ("flow", 20, "euler"),
    "consistency": ("consistency", 4, ""),
}
# The broad Gaussian experts below (std 0.5) let the denoised estimate follow x; a confident model
# (the test data's std 0.05) ignores x, and no Jacobian-based guidance can then move it.
TOLERANCE = {"ddpm": 0.01, "edm": 0.01, "flow": 0.01, "consistency": 0.05}
PREFIX = np.tile(np.array([[-0.2, 0.5]], np.float32), (6, 1))
OBS = [dict(proprio=np.zeros(4, np.float32))] * 2


def write_family(root, fam):
    for name, mean in (("a", [-0.6, 0.2]), ("b", [0.3, -0.1])):
        m = root / "models" / f"{name}_{fam}"
        m.mkdir(parents=True)
        fp = "" if fam == "ddpm" else f"family: {fam}\nfamily_params: {{sigma_min: 0.002, sigma_max: 80.0}}\n"
        m.joinpath("expert.yaml").write_text(
            "plugin: gaussian\nmodality: state\nstate_dim: 4\naction_dim: 2\nhorizon: 8\nn_obs_steps: 2\n"
            f"n_action_steps: 4\ndt: 0.1\nmean: {mean}\nstd: 0.5\nschedule: {{num_train_timesteps: 100, "
            "beta_schedule: squaredcos_cap_v2, prediction_type: epsilon, clip_sample: false}\n" + fp)
    kind, steps, method = FAMILIES[fam]
    sampler = f"{{kind: {kind}, steps: {steps}" + (f", method: {method}}}" if method else "}")
    (root / "policies").mkdir(exist_ok=True)
    p = root / "policies" / f"{fam}.yaml"
    p.write_text(f"name: {fam}\nexperts: [{{name: a, model: a_{fam}}}, {{name: b, model: b_{fam}}}]\n"
                 f"weights: {{a: 0.5, b: 0.5}}\nsampler: {sampler}\n")
    return p


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    root = tmp_path_factory.mktemp("rt")
    pols = [str(write_family(root, f)) for f in FAMILIES]
    for m in ("hold", "ga", "gb"):
        shutil.copytree(DATA / "models" / m, root / "models" / m)
    # hold has no vjp; a copy of it may fall back to inpainting.
    (root / "policies" / "hold_fallback.yaml").write_text(
        "name: hold_fallback\nexperts: [{name: hold, model: hold}]\nsampler: {kind: ddpm, steps: 100}\n"
        "real_time: {method: rtc, fallback: inpaint}\n")
    pols += [str(DATA / "policies" / "hold.yaml"), str(root / "policies" / "hold_fallback.yaml"),
             str(DATA / "policies" / "gab.yaml")]
    s = Server(write_config(root / "cfg", pols, model_repository=root / "models"))
    yield s
    assert s.stop() == 0


@pytest.fixture(scope="module")
def client(server):
    c = server.client()
    yield c
    c.close()


def hard(method, **kw):
    return dict(prefix=PREFIX, delay=4, mask_horizon=4, schedule="hard", method=method, beta_max=1000, **kw)


@pytest.mark.parametrize("fam", list(FAMILIES))
@pytest.mark.parametrize("weights", [dict(a=1.0, b=0.0), None], ids=["one_expert", "composed"])
def test_rtc_with_a_full_mask_and_a_large_beta_reproduces_the_prefix(client, fam, weights):
    plain = client.predict(fam, OBS, seed=3, weights=weights)
    r = client.predict(fam, OBS, seed=3, weights=weights, real_time=hard("rtc"))
    assert r.real_time["method"] == "rtc" and r.real_time["prefix_steps"] == 6
    err = float(np.abs(r.actions[:4] - PREFIX[:4]).max())
    assert err <= TOLERANCE[fam], (fam, err)
    assert float(np.abs(plain.actions[:4] - PREFIX[:4]).max()) > 10 * TOLERANCE[fam]  # it had to move


@pytest.mark.parametrize("fam", list(FAMILIES))
def test_inpainting_returns_the_prefix_for_the_steps_that_run(client, fam):
    r = client.predict(fam, OBS, seed=5, real_time=dict(prefix=PREFIX, delay=3, method="inpaint"))
    assert r.real_time["method"] == "inpaint"
    np.testing.assert_allclose(r.actions[:3], PREFIX[:3], atol=1e-5)


@pytest.mark.parametrize("fam", list(FAMILIES))
def test_bid_returns_the_candidate_closest_to_the_prefix(client, fam):
    errs_plain, errs_bid = [], []
    for seed in range(6):
        rt = dict(prefix=PREFIX, delay=2, method="bid")
        one = client.predict(fam, OBS, seed=seed, real_time=rt, sampler=dict(candidates=1))
        plain = client.predict(fam, OBS, seed=seed)
        np.testing.assert_array_equal(one.actions, plain.actions)  # candidate 0 is the plain chunk
        many = client.predict(fam, OBS, seed=seed, real_time=rt, sampler=dict(candidates=8))
        assert many.real_time["prefix_error"] <= one.real_time["prefix_error"] + 1e-6
        errs_plain.append(one.real_time["prefix_error"])
        errs_bid.append(many.real_time["prefix_error"])
    assert np.mean(errs_bid) < np.mean(errs_plain)


def test_a_session_forms_the_prefix_from_the_chunk_it_sent(client):
    with client.session("ddpm", robot_id="rt-s", episode_id="e1") as s:
        first = s.predict(OBS[0], seed=1)
        got = s.predict(OBS[0], seed=2, real_time=dict(delay=2, executed=3, method="inpaint"))
    want = client.predict("ddpm", OBS, seed=2,
                          real_time=dict(prefix=first.actions[3:], delay=2, method="inpaint"))
    np.testing.assert_array_equal(got.actions, want.actions)
    np.testing.assert_allclose(got.actions[:2], first.actions[3:5], atol=1e-5)


def test_the_session_form_needs_a_chunk_first(client):
    with client.session("ddpm", robot_id="rt-s2", episode_id="e1") as s:
        with pytest.raises(grpc.RpcError) as e:
            s.predict(OBS[0], seed=1, real_time=dict(delay=2, executed=3))
    assert e.value.code() == grpc.StatusCode.INVALID_ARGUMENT
    assert "real_time.prefix" in e.value.details()


@pytest.mark.parametrize("rt,sampler,field", [
    (dict(prefix=np.zeros(7, np.float32), delay=1), None, "real_time.prefix"),
    (dict(prefix=np.zeros((9, 2), np.float32), delay=1), None, "real_time.prefix"),
    (dict(prefix=np.full((4, 2), np.nan, np.float32), delay=1), None, "real_time.prefix[0]"),
    (dict(prefix=np.zeros((8, 2), np.float32), delay=8), None, "real_time.delay"),
    (dict(prefix=np.zeros((3, 2), np.float32), delay=4), None, "real_time.delay"),
    (dict(prefix=np.zeros((4, 2), np.float32), delay=2, mask_horizon=6), None, "real_time.mask_horizon"),
    (dict(prefix=np.zeros((4, 2), np.float32), delay=2, method="magic"), None, "real_time.method"),
    (dict(prefix=np.zeros((4, 2), np.float32), delay=2, schedule="cubic"), None, "real_time.schedule"),
    (dict(prefix=np.zeros((4, 2), np.float32), delay=2, beta_max=-1), None, "real_time.beta_max"),
    (dict(prefix=np.zeros((4, 2), np.float32), delay=2, method="bid"), dict(candidates=65), "sampler.candidates"),
    (dict(prefix=np.zeros((4, 2), np.float32), delay=2, method="rtc"), dict(candidates=4), "sampler.candidates"),
    (None, dict(candidates=4), "sampler.candidates"),
    (dict(prefix=[], delay=0), None, "real_time.prefix"),
])
def test_bad_real_time_fields_are_invalid_argument_naming_the_field(client, rt, sampler, field):
    with pytest.raises(grpc.RpcError) as e:
        client.predict("ddpm", OBS, seed=1, real_time=rt, sampler=sampler)
    assert e.value.code() == grpc.StatusCode.INVALID_ARGUMENT
    assert e.value.details().startswith(field), e.value.details()


def test_rtc_on_an_expert_without_vjp_names_it_unless_the_policy_falls_back(client):
    obs = [dict(proprio=np.zeros(4, np.float32))] * 1
    prefix = np.zeros((2, 4), np.float32)
    with pytest.raises(grpc.RpcError) as e:
        client.predict("hold", obs, seed=1, real_time=dict(prefix=prefix, delay=1, method="rtc"))
    assert e.value.code() == grpc.StatusCode.INVALID_ARGUMENT
    assert "expert 'hold'" in e.value.details() and "vjp" in e.value.details()
    r = client.predict("hold_fallback", obs, seed=1, real_time=dict(prefix=prefix, delay=1))
    assert r.real_time["method"] == "inpaint"
    # Without real_time, hold's policy describes inpaint as its default (it has no vjp).
    d = client.describe("hold")
    assert d["real_time_method"] == "inpaint" and "rtc" not in d["real_time_methods"]
    assert d["experts"][0]["vjp"] is False
    d = client.describe("ddpm")
    assert d["real_time_method"] == "rtc" and all(e["vjp"] for e in d["experts"])


def run_sim(*args):
    return subprocess.run([str(require_binary("omnid-sim"))] + list(args), capture_output=True, text=True,
                          timeout=600)


@pytest.fixture(scope="module")
def sim_server(tmp_path_factory):
    s = Server(write_config(tmp_path_factory.mktemp("rtsim"), [str(REPO / "config" / "policies" / "gab.yaml")],
                            model_repository=REPO / "config" / "models"))
    yield s
    assert s.stop() == 0


@pytest.mark.parametrize("strategy", ["naive", "weighted_average", "ensemble", "rtc", "bid"])
def test_fixed_latency_rollouts_are_deterministic_at_any_parallel(sim_server, tmp_path, strategy):
    runs = []
    for parallel in (1, 3):
        out = tmp_path / f"{strategy}_{parallel}.json"
        p = run_sim("rollout", "--task", "lift", "--episodes", "3", "--parallel", str(parallel), "--quiet",
                    "--seed", "7", "--server", sim_server.address, "--policy", "gab", "--latency", "fixed:3",
                    "--async", strategy, "--json", str(out))
        assert p.returncode == 0, p.stderr
        r = json.loads(out.read_text())
        assert r["errors"] == 0 and r["latency"] == "fixed:3" and r["async"] == strategy
        runs.append([(e["seed"], e["length"], e["boundary_jerk_m"], e["within_jerk_m"], e["starved_steps"],
                      e["latency_steps"]) for e in r["per_episode"]])
        assert all(set(e["latency_steps"]) == {3} for e in r["per_episode"])
        assert all(e["starved_steps"] >= 3 for e in r["per_episode"])  # the first chunk arrives at step 3
    assert runs[0] == runs[1]


def test_stop_the_world_and_fixed_zero_latency_drive_the_same_episodes(sim_server, tmp_path):
    lengths = []
    for lat in ("none", "fixed:0"):
        out = tmp_path / f"{lat}.json"
        p = run_sim("rollout", "--task", "lift", "--episodes", "2", "--quiet", "--seed", "3",
                    "--server", sim_server.address, "--policy", "gab", "--latency", lat, "--json", str(out))
        assert p.returncode == 0, p.stderr
        r = json.loads(out.read_text())
        lengths.append([(e["length"], e["success"]) for e in r["per_episode"]] + [r["requests"]])
    assert lengths[0] == lengths[1]


def test_bad_latency_and_strategy_are_command_line_errors(sim_server):
    for args, what in ((["--latency", "fixed:-1"], "--latency"), (["--latency", "soon"], "--latency"),
                       (["--latency", "fixed:2", "--async", "psychic"], "--async"),
                       (["--async", "rtc"], "--async")):
        p = run_sim("rollout", "--task", "lift", "--episodes", "1", "--server", sim_server.address,
                    "--policy", "gab", *args)
        assert p.returncode == 2 and what in p.stderr, (args, p.stderr)
