"""The shipped, trained experts (config/models, config/policies) served by the real server and
driven in closed loop by omnid-sim. The pipeline must work; success is not asserted here
(docs/results.md has the measured rates)."""
from __future__ import annotations

import json
import subprocess

import pytest

from omnid_testing import BUILD, REPO, Server, require_binary, write_config

POLICY = REPO / "config" / "policies" / "lift.yaml"
GATED = REPO / "config" / "policies" / "lift_gated.yaml"


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    if not POLICY.exists():
        pytest.skip("no trained lift policy shipped (scripts/train-all.sh makes it)")
    if not (BUILD / "plugins" / "libomnid_dp_native.so").exists():
        pytest.skip("dp_native plugin not built")
    policies = [str(POLICY)] + ([str(GATED)] if GATED.exists() else [])
    s = Server(write_config(tmp_path_factory.mktemp("shipped"), policies, model_repository=REPO / "config" / "models"))
    yield s
    assert s.stop() == 0


def test_lift_policy_describes_its_trained_experts(server):
    d = server.client().describe("lift")
    assert d["action_dim"] == 4 and d["horizon"] == 16 and d["n_obs_steps"] == 2
    assert all(e["plugin"] == "dp_native" for e in d["experts"])


def test_a_few_closed_loop_episodes_of_the_composed_and_a_single_expert(server, tmp_path):
    sim = require_binary("omnid-sim")
    names = [e["name"] for e in server.client().describe("lift")["experts"]]
    for args in ([], ["--weights", "%s=1" % names[0]]):
        out = tmp_path / "r.json"
        p = subprocess.run([str(sim), "rollout", "--task", "lift", "--episodes", "2", "--parallel", "2", "--quiet",
                            "--seed", "11", "--server", server.address, "--policy", "lift", "--json", str(out)] + args,
                           capture_output=True, text=True, timeout=600)
        assert p.returncode == 0, p.stderr
        r = json.loads(out.read_text())
        assert r["episodes"] == 2 and r["errors"] == 0, r
        assert r["requests"] >= 2


def test_the_gated_policy_runs_its_learned_gate_in_closed_loop(server, tmp_path):
    if not GATED.exists():
        pytest.skip("no gated lift policy shipped (scripts/train-gates.sh makes its gate)")
    sim = require_binary("omnid-sim")
    d = server.client().describe("lift_gated")
    assert d["gate"] == "lift_gate"
    before = server.metric("omnid_expert_calls_total", policy="lift_gated", expert="lift_gate", call="gate")
    out = tmp_path / "g.json"
    p = subprocess.run([str(sim), "rollout", "--task", "lift", "--variant", "depth_noise", "--episodes", "1", "--quiet",
                        "--seed", "11", "--server", server.address, "--policy", "lift_gated", "--json", str(out)],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    r = json.loads(out.read_text())
    assert r["episodes"] == 1 and r["errors"] == 0, r
    # Every request of the episode was weighted by the gate.
    after = server.metric("omnid_expert_calls_total", policy="lift_gated", expert="lift_gate", call="gate")
    assert after - before >= r["requests"]
