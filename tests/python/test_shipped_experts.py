"""The shipped, trained experts (config/models, config/policies) served by the real server on the
shipped config/server.yaml and driven in closed loop by omnid-sim. The pipeline must work; success
is not asserted here (docs/results.md has the measured rates)."""
from __future__ import annotations

import json
import subprocess

import pytest
import yaml

from omnid_testing import BUILD, REPO, Server, require_binary

CONFIG = REPO / "config"
POLICY = CONFIG / "policies" / "lift.yaml"
STACK = CONFIG / "policies" / "stack.yaml"


def shipped_config(directory):
    """config/server.yaml as shipped, with its relative paths made absolute, loopback ports and the
    outcomes database in `directory` (so that the test writes nothing into the checkout)."""
    cfg = yaml.safe_load((CONFIG / "server.yaml").read_text())
    here = lambda p: str((CONFIG / p).resolve())  # noqa: E731
    cfg["plugin_dirs"] = [here(p) for p in cfg.get("plugin_dirs", [])] + [str(BUILD / "plugins")]
    cfg["model_repository"] = here(cfg["model_repository"])
    cfg["policies"] = [here(p) for p in cfg["policies"]]
    cfg["experiments"] = [here(p) for p in cfg.get("experiments", [])]
    cfg["outcomes_db"] = str(directory / "outcomes.sqlite")
    cfg["listen"] = "127.0.0.1:0"
    cfg["metrics_listen"] = "127.0.0.1:0"
    out = directory / "server.yaml"
    out.write_text(yaml.safe_dump(cfg))
    return out


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    if not POLICY.exists():
        pytest.skip("no trained lift policy shipped (python3 -m omnid_train.pipeline makes it)")
    if not (BUILD / "plugins" / "libomnid_dp_native.so").exists():
        pytest.skip("dp_native plugin not built")
    s = Server(shipped_config(tmp_path_factory.mktemp("shipped")))
    yield s
    assert s.stop() == 0


def rollout(server, tmp_path, task, policy, *args, episodes=2, variant="nominal"):
    sim = require_binary("omnid-sim")
    out = tmp_path / ("%s.json" % policy)
    p = subprocess.run([str(sim), "rollout", "--task", task, "--variant", variant, "--episodes", str(episodes),
                        "--parallel", "2", "--quiet", "--seed", "11", "--server", server.address, "--policy", policy,
                        "--json", str(out)] + list(args), capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    r = json.loads(out.read_text())
    assert r["episodes"] == episodes and r["errors"] == 0, r
    assert r["requests"] >= episodes
    return r


def test_the_shipped_server_yaml_serves_every_shipped_policy(server):
    shipped = {yaml.safe_load(f.read_text())["name"] for f in (CONFIG / "policies").glob("*.yaml")}
    assert set(server.client().list_policies()) == shipped


def test_lift_policy_describes_its_trained_experts(server):
    d = server.client().describe("lift")
    assert d["action_dim"] == 4 and d["horizon"] == 16 and d["n_obs_steps"] == 2
    assert all(e["plugin"] == "dp_native" for e in d["experts"])
    # What a client must send, per camera: the point-cloud expert's cameras need depth,
    # intrinsics and extrinsics at any size; the RGB expert's need rgb at 84 x 84.
    cams = {c["name"]: c for c in d["cameras"]}
    assert cams["front"]["fields"] == ["rgb", "depth", "intrinsics", "extrinsics"]
    assert (cams["front"]["width"], cams["front"]["height"], cams["front"]["any_size"]) == (84, 84, False)
    assert cams["side"]["fields"] == ["depth", "intrinsics", "extrinsics"] and cams["side"]["any_size"]
    assert cams["wrist"]["fields"] == ["rgb"]
    assert {e["name"]: e["model"] for e in d["experts"]} == {"lift_rgb": "lift_rgb", "lift_pc": "lift_pc",
                                                             "lift_state": "lift_state"}
    gated = {e["name"]: e["model"] for e in server.client().describe("lift_dit_cm_gated")["experts"]}
    assert gated == {"lift_rgb": "lift_rgb_dit_cm", "lift_pc": "lift_pc_cm"}


def test_a_few_closed_loop_episodes_of_the_composed_and_a_single_expert(server, tmp_path):
    names = [e["name"] for e in server.client().describe("lift")["experts"]]
    rollout(server, tmp_path, "lift", "lift")
    rollout(server, tmp_path, "lift", "lift", "--weights", "%s=1" % names[0])


def test_the_arm_policy_drives_the_arm_in_closed_loop(server, tmp_path):
    """The arm's expert over the same action as the gripper's: two episodes on omnid-sim --robot
    arm, every request answered (success is measured in docs/results.md, not pinned here)."""
    if not (CONFIG / "policies" / "arm_lift.yaml").exists():
        pytest.skip("no arm policy shipped (python3 -m omnid_train.pipeline arm_lift_rgb_dit_edm_more)")
    d = server.client().describe("arm_lift")
    assert [e["model"] for e in d["experts"]] == ["arm_lift_rgb_dit_edm_more"] and d["action_dim"] == 4
    r = rollout(server, tmp_path, "lift", "arm_lift", "--robot", "arm")
    assert r["requests"] >= 2 and r["errors"] == 0


def test_the_arm_stack_policy_stacks_on_the_arm_with_masks(server, tmp_path):
    """arm_stack: the mask expert trained on the arm's stack demos serves an episode on the arm
    without an error (success is measured in docs/results.md, not pinned here)."""
    if not (CONFIG / "policies" / "arm_stack.yaml").exists():
        pytest.skip("no arm stack policy shipped (python3 -m omnid_train.pipeline arm_stack_mask_pad)")
    d = server.client().describe("arm_stack")
    assert [e["model"] for e in d["experts"]] == ["arm_stack_mask_pad"] and d["action_dim"] == 4
    r = rollout(server, tmp_path, "stack", "arm_stack", "--robot", "arm", episodes=1)
    assert r["requests"] >= 2 and r["errors"] == 0


@pytest.mark.parametrize("policy, family, steps, gates", [
    ("arm_lift_cm", "consistency", 2, []),
    ("arm_lift_flow", "flow", 3, []),
    ("arm_lift_flow_gated", "flow", 3, ["arm_lift_flow_gate", "lift_health"])])
def test_the_arms_few_step_policies_drive_the_arm(server, tmp_path, policy, family, steps, gates):
    """The arm's consistency student and its flow experts, composed and gated: each request runs
    the family's sampler for its steps on the arm, and a gated one runs both gates on every request."""
    if not (CONFIG / "policies" / ("%s.yaml" % policy)).exists():
        pytest.skip("no %s policy shipped (python3 -m omnid_train.pipeline)" % policy)
    d = server.client().describe(policy)
    assert d["family"] == family and d["sampler"]["steps"] == steps, d
    assert d.get("gate", "") == ",".join(gates), d
    predicts = lambda: server.metric("omnid_expert_calls_total", policy=policy, call="predict")  # noqa: E731
    gate_calls = lambda g: server.metric("omnid_expert_calls_total", policy=policy, expert=g, call="gate")  # noqa: E731
    before, gates_before = predicts(), [gate_calls(g) for g in gates]
    r = rollout(server, tmp_path, "lift", policy, "--robot", "arm", episodes=1)
    experts = len(d["experts"])
    assert steps <= predicts() - before <= steps * experts * r["requests"]
    for g, b in zip(gates, gates_before):
        assert gate_calls(g) - b >= r["requests"], g


@pytest.mark.parametrize("task, policy, gate, health", [
    ("lift", "lift_gated", "lift_gate", "lift_health"),
    ("stack", "stack_gated", "stack_gate", "stack_health"),
    ("lift", "lift_bev_gated", "lift_bev_gate", "lift_health"),
    ("lift", "lift_bev_more_gated", "lift_bev_more_gate", "lift_health"),
    ("lift", "lift_dit_cm_gated_bf16", "lift_gate", "lift_health"),
    ("stack", "stack_mask_pad_gated", "stack_mask_pad_gate", "stack_mask_pad_health"),
    ("stack", "stack_bev_gated", "stack_bev_gate", "stack_bev_health")])
def test_the_gated_policy_runs_its_learned_gate_in_closed_loop(server, tmp_path, task, policy, gate, health):
    if not (CONFIG / "policies" / ("%s.yaml" % policy)).exists():
        pytest.skip("no %s policy shipped (python3 -m omnid_train.pipeline makes its gate)" % policy)
    d = server.client().describe(policy)
    gates = [gate, health]  # the learned gate, then the sensor-health gate
    assert d["gate"] == ",".join(gates)
    calls = lambda g: server.metric("omnid_expert_calls_total", policy=policy, expert=g, call="gate")  # noqa: E731
    before = [calls(g) for g in gates]
    r = rollout(server, tmp_path, task, policy, episodes=1, variant="depth_noise")
    # Every request of the episode was weighted by both gates, and the weights reported sum to 1.
    for g, b in zip(gates, before):
        assert calls(g) - b >= r["requests"], g
    assert abs(sum(r["mean_applied_weights"].values()) - 1) < 1e-4, r["mean_applied_weights"]


@pytest.mark.parametrize("variant, dead, cameras", [("dead_depth", "pc", "front,side"),
                                                    ("dead_rgb", "rgb", "front,wrist")])
def test_the_gated_lift_policy_moves_weight_off_a_dead_camera(server, tmp_path, variant, dead, cameras):
    """omnid-sim's dead_depth (a camera's depth all invalid) and dead_rgb (its RGB black), over
    closed-loop episodes of lift_gated: with every camera the expert reads dead, the expert gets no
    weight; with one of its two dead (front), less weight than on nominal."""
    weights = lambda *a: rollout(server, tmp_path, "lift", "lift_gated", *a, episodes=1,  # noqa: E731
                                 variant=variant)["mean_applied_weights"]
    every = weights("--dead-cameras", cameras)
    assert set(every) == {"lift_rgb", "lift_pc"}, every
    assert every["lift_" + dead] < 0.02, every
    nominal = rollout(server, tmp_path, "lift", "lift_gated", episodes=1)["mean_applied_weights"]
    front = weights("--dead-cameras", "front")
    assert front["lift_" + dead] < nominal["lift_" + dead] - 0.05, (front, nominal)


def test_the_stack_policy_runs_its_trained_experts_in_closed_loop(server, tmp_path):
    if not STACK.exists():
        pytest.skip("no trained stack policy shipped (python3 -m omnid_train.pipeline makes its experts)")
    d = server.client().describe("stack")
    assert d["action_dim"] == 4 and all(e["plugin"] == "dp_native" for e in d["experts"])
    rollout(server, tmp_path, "stack", "stack", episodes=1)


@pytest.mark.parametrize("task, partner", [("lift", "lift_rgb"), ("stack", "stack_mask_pad")])
def test_the_bev_policy_runs_omnid_bev_expert_in_closed_loop(server, tmp_path, task, partner):
    """<task>_bev: the trained BEV expert reads front, side and wrist with their cameras; under
    camera_shift (poses moved each episode, reported in the bundle) it runs alone and composed."""
    policy = "%s_bev" % task
    if not (CONFIG / "policies" / ("%s.yaml" % policy)).exists():
        pytest.skip("no %s policy shipped (python3 -m omnid_train.pipeline makes its BEV expert)" % policy)
    d = server.client().describe(policy)
    cams = {c["name"] for c in d["cameras"]}
    assert {"front", "side", "wrist"} <= cams, d["cameras"]
    assert {e["name"] for e in d["experts"]} == {policy, partner}
    alone = rollout(server, tmp_path, task, policy, "--weights", "%s=1" % policy, episodes=1,
                    variant="camera_shift")
    assert alone["mean_applied_weights"][policy] == pytest.approx(1.0), alone["mean_applied_weights"]
    both = rollout(server, tmp_path, task, policy, episodes=1, variant="camera_shift")
    assert all(w > 0.1 for w in both["mean_applied_weights"].values()), both["mean_applied_weights"]


@pytest.mark.parametrize("policy", ["lift_cm", "lift_cm_gated", "lift_dit_cm", "lift_dit_cm_gated",
                                    "lift_dit_cm_gated_bf16"])
def test_the_few_step_policies_run_their_consistency_students_in_closed_loop(server, tmp_path, policy):
    if not (CONFIG / "policies" / ("%s.yaml" % policy)).exists():
        pytest.skip("no %s policy shipped (python3 -m omnid_train.pipeline makes its experts)" % policy)
    d = server.client().describe(policy)
    assert d["family"] == "consistency" and d["sampler"]["kind"] == "consistency", d
    calls = lambda: server.metric("omnid_expert_calls_total", policy=policy, call="predict")  # noqa: E731
    before = calls()
    r = rollout(server, tmp_path, "lift", policy, episodes=1)
    # Two consistency steps a chunk: two predict calls per expert and request (batched or not,
    # at most 2 x 2 x requests rows; at least one call per step).
    assert 2 <= calls() - before <= 4 * r["requests"]


@pytest.mark.parametrize("policy", ["lift_flow", "lift_flow_gated"])
def test_the_flow_policies_run_their_rectified_flow_experts_in_closed_loop(server, tmp_path, policy):
    if not (CONFIG / "policies" / ("%s.yaml" % policy)).exists():
        pytest.skip("no %s policy shipped (python3 -m omnid_train.pipeline makes its experts)" % policy)
    d = server.client().describe(policy)
    assert d["family"] == "flow" and d["sampler"]["kind"] == "flow" and d["sampler"]["steps"] == 3, d
    calls = lambda: server.metric("omnid_expert_calls_total", policy=policy, call="predict")  # noqa: E731
    before = calls()
    r = rollout(server, tmp_path, "lift", policy, episodes=1)
    # Three Euler steps a chunk: three predict calls per expert and request at most.
    assert 3 <= calls() - before <= 6 * r["requests"]


def test_the_dual_resolution_policy_asks_for_168_views_and_runs_in_closed_loop(server, tmp_path):
    """lift_dual: the dual-resolution expert declares front and wrist at 168 x 168 (the server
    makes its 84 view by area resize); omnid-sim renders them at that size for it."""
    if not (CONFIG / "policies" / "lift_dual.yaml").exists():
        pytest.skip("no lift_dual policy shipped (python3 -m omnid_train.pipeline lift_rgb_dual)")
    cams = {c["name"]: c for c in server.client().describe("lift_dual")["cameras"]}
    for cam in ("front", "wrist"):
        assert (cams[cam]["width"], cams[cam]["height"]) == (168, 168), cams
    r = rollout(server, tmp_path, "lift", "lift_dual", episodes=1)
    assert r["errors"] == 0 and r["mean_applied_weights"] == {"lift_rgb_dual": pytest.approx(1.0)}, r


def test_observing_ahead_runs_the_same_episodes_and_finds_each_older_frame_encoded(server, tmp_path):
    """omnid-sim --observe-ahead sends each chunk's older frame as it is rendered (observe-only):
    the episodes are those of the plain rollout (same seeds, same lengths and weights), and every
    request finds its older frame in the session's cache, per expert that encodes per frame."""
    policy = "lift_dit_cm_gated"
    hits = lambda: server.metric("omnid_frame_cache_total", result="hit")  # noqa: E731
    before = hits()
    plain = rollout(server, tmp_path, "lift", policy)
    plain_hits, before = hits() - before, hits()
    ahead = rollout(server, tmp_path, "lift", policy, "--observe-ahead")
    key = lambda r: [(e["seed"], e["success"], e["length"]) for e in r["per_episode"]]  # noqa: E731
    assert key(ahead) == key(plain)
    for name, w in plain["mean_applied_weights"].items():
        assert ahead["mean_applied_weights"][name] == pytest.approx(w, abs=1e-5)
    assert ahead["requests"] == plain["requests"]
    # plain: a request's two frames are both new; ahead: the older one is a hit for both experts
    # on every request after an episode's first (and for the observe-only call before it)
    assert hits() - before >= plain_hits + 2 * (plain["requests"] - 2)
