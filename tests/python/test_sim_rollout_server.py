"""omnid-sim's closed loop through the real server: Gaussian experts drive the lift task (the task
is expected to fail; the loop must run end to end: sessions, chunks, latency, JSON)."""
from __future__ import annotations

import json
import subprocess

import pytest

from omnid_testing import BIN, REPO, Server, require_binary, write_config


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    # config/'s demo policy: two 4-D Gaussian experts that read proprio (4 = eef_pos + gripper).
    s = Server(write_config(tmp_path_factory.mktemp("sim"), [str(REPO / "config" / "policies" / "gab.yaml")],
                            model_repository=REPO / "config" / "models"))
    yield s
    assert s.stop() == 0


def run_sim(*args, timeout=300):
    sim = require_binary("omnid-sim")
    return subprocess.run([str(sim)] + list(args), capture_output=True, text=True, timeout=timeout)


def test_rollout_through_the_server_runs_the_loop(server, tmp_path):
    out = tmp_path / "r.json"
    p = run_sim("rollout", "--task", "lift", "--episodes", "2", "--parallel", "2", "--seed", "3", "--quiet",
                "--server", server.address, "--policy", "gab", "--weights", "ga=0.3,gb=0.7", "--json", str(out))
    assert p.returncode == 0, p.stderr
    r = json.loads(out.read_text())
    assert r["episodes"] == 2 and 0.0 <= r["success_rate"] <= 1.0
    assert r["errors"] == 0 and all("error" not in e for e in r["per_episode"])
    assert r["requests"] >= 2 and r["n_obs_steps"] == 2
    assert r["latency_ms"]["p50"] > 0
    # Each worker is one robot: the server saw StreamPredict requests for the policy.
    assert server.metric("omnid_requests_total", policy="gab", code="OK") >= 2


def test_rollout_with_an_unknown_policy_says_so(server):
    p = run_sim("rollout", "--task", "lift", "--episodes", "1", "--quiet", "--server", server.address,
                "--policy", "nope")
    assert p.returncode == 2
    assert "no policy named 'nope'" in p.stderr


def test_sweep_writes_csv_and_png_for_each_variant_and_weight(server, tmp_path):
    csv_path, png = tmp_path / "s.csv", tmp_path / "s.png"
    p = run_sim("sweep", "--server", server.address, "--policy", "gab", "--task", "lift", "--experts", "ga,gb",
                "--grid", "0.5", "--episodes", "1", "--variant", "nominal,lighting", "--csv", str(csv_path),
                "--png", str(png))
    assert p.returncode == 0, p.stderr
    rows = csv_path.read_text().strip().splitlines()
    assert rows[0].startswith("variant,w_ga,w_gb,episodes,successes,success_rate,ci95_low,ci95_high")
    assert rows[0].endswith(",errors,subgoals")
    assert len(rows) == 1 + 2 * 3  # header + 2 variants x {0, 0.5, 1}
    assert [r.split(",")[1] for r in rows[1:4]] == ["0", "0.5", "1"]
    assert png.read_bytes()[:4] == b"\x89PNG"
    assert json.loads(p.stdout)["points"] == 6
    assert "[6/6] lighting" in p.stderr  # progress per point


def test_sweep_refuses_a_grid_that_does_not_reach_one(server, tmp_path):
    p = run_sim("sweep", "--server", server.address, "--policy", "gab", "--task", "lift", "--experts", "ga,gb",
                "--grid", "0.3")
    assert p.returncode != 0 and "--grid" in p.stderr


def test_ab_runs_robots_reports_outcomes_and_draws_the_arms(tmp_path):
    cfg = write_config(tmp_path, [str(REPO / "config" / "policies" / "gab.yaml")],
                       model_repository=REPO / "config" / "models",
                       extra="experiments: [%s]\noutcomes_db: %s\n" % (REPO / "tests" / "data" / "sim_experiments",
                                                                        tmp_path / "o.db"))
    s = Server(cfg)
    out, png = tmp_path / "ab.json", tmp_path / "ab.png"
    p = run_sim("ab", "--server", s.address, "--experiment", "gab_ab", "--task", "lift", "--robots", "2",
                "--episodes", "4", "--quiet", "--json", str(out), "--png", str(png))
    assert p.returncode == 0, p.stderr
    r = json.loads(out.read_text())
    assert r["reported"] == 4 and r["mode"] == "thompson"
    assert sum(a["episodes"] for a in r["arms"].values()) == 4
    assert png.read_bytes()[:4] == b"\x89PNG"
    assert "traffic" in p.stdout
    rep = s.client().get_experiment("gab_ab")
    assert sum(a["episodes"] for a in rep["arms"].values()) == 4
    assert s.stop() == 0
