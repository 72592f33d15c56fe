"""The learned gate on the real server: a policy of three dp_native fixture experts (state, rgb,
point cloud) with `gate:` a gate_learned folder. The weights the response reports come from the gate,
sum to 1, match the PyTorch gate on the same features, and a dropped expert gets 0."""
from __future__ import annotations

import sys

import numpy as np
import pytest

from omnid_testing import BUILD, REPO, Server, write_config

grpc = pytest.importorskip("grpc")
torch = pytest.importorskip("torch")
sys.path.insert(0, str(REPO / "training"))

from omnid_train.export import load_expert, save_expert  # noqa: E402
from omnid_train.fixtures import small_expert  # noqa: E402
from omnid_train.gate import LearnedGate, load_gate, save_gate  # noqa: E402

NAMES = ["st", "cam", "pc"]
MODELS = {"st": "fx_state", "cam": "fx_rgb", "pc": "fx_pc"}
MODALITIES = {"st": "state", "cam": "rgb", "pc": "pointcloud"}


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    for lib in ("libomnid_dp_native.so", "libomnid_gate_learned.so"):
        if not (BUILD / "plugins" / lib).exists():
            pytest.skip(lib + " not built")
    d = tmp_path_factory.mktemp("gate_learned")
    repo = d / "models"
    for i, n in enumerate(NAMES):
        save_expert(small_expert(MODALITIES[n], seed=i), str(repo / MODELS[n]))
    experts = {n: load_expert(str(repo / MODELS[n])) for n in NAMES}
    # A random gate (not the zero-initialised last layer), so the weights are far from uniform.
    gate = LearnedGate([experts[n].cond_dim for n in NAMES], [16], temperature=1.0)
    g = torch.Generator().manual_seed(5)
    with torch.no_grad():
        for p in gate.layers.parameters():
            p.copy_(torch.randn(p.shape, generator=g) * 0.3)
    save_gate(gate, NAMES, str(repo / "lgate"), [{"modality": MODALITIES[n]} for n in NAMES])
    policy = d / "lg.yaml"
    policy.write_text("name: lg\n"
                      "experts:\n" + "".join(f"  - {{name: {n}, model: {MODELS[n]}}}\n" for n in NAMES) +
                      "weights: {st: 1.0, cam: 0.0, pc: 0.0}\n"
                      "gate: lgate\n"
                      "sampler: {kind: ddim, steps: 3}\n")
    s = Server(write_config(d, [str(policy)], model_repository=repo))
    c = s.client()
    yield c, experts, load_gate(str(repo / "lgate"))[0]
    c.close()
    assert s.stop() == 0


def look_at(eye):
    eye = np.asarray(eye, np.float64)
    fwd = -eye / np.linalg.norm(eye)
    right = np.cross(fwd, [0, 0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(fwd, right)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = right, down, fwd, eye
    return m


def observations(seed, cameras=("front", "wrist", "side"), depth=True):
    rng = np.random.default_rng(seed)
    eyes = {"front": [0.9, 0, 0.6], "wrist": [0.05, 0.02, 0.7], "side": [0, 0.9, 0.6]}
    obs = []
    for _ in range(2):
        views = {}
        for cam in cameras:
            v = dict(rgb=rng.integers(0, 256, (84, 84, 3), dtype=np.uint8), intrinsics=[80, 80, 41.5, 41.5],
                     extrinsics=look_at(eyes[cam]))
            if depth:
                v["depth"] = rng.uniform(0.6, 1.4, (84, 84)).astype(np.float32)
            views[cam] = v
        obs.append(dict(proprio=rng.uniform(-0.3, 0.3, 4).astype(np.float32), views=views))
    return obs


def reference(experts, gate, obs, mask):
    """The PyTorch gate on the state and rgb experts' features (these are deterministic)."""
    proprio = torch.from_numpy(np.stack([o["proprio"] for o in obs]))[None]
    feats = [experts["st"].encode({"proprio": proprio})]
    if mask[1]:
        rgb = {f"{c}_rgb": torch.from_numpy(np.stack([o["views"][c]["rgb"] for o in obs]))[None]
               for c in ("front", "wrist")}
        rgb["proprio"] = proprio
        feats.append(experts["cam"].encode(rgb))
    else:
        feats.append(torch.zeros(1, experts["cam"].cond_dim))
    feats.append(torch.zeros(1, experts["pc"].cond_dim))
    with torch.no_grad():
        return gate(feats, torch.tensor([mask], dtype=torch.float32))[0].numpy()


def test_weights_come_from_the_gate_and_sum_to_one(served):
    client, _, _ = served
    seen = []
    for seed in range(3):
        r = client.predict("lg", observations(seed), seed=seed)
        assert r.weight_source == "gate"
        assert r.skipped_experts == []
        w = r.applied_weights
        assert set(w) == set(NAMES)
        assert sum(w.values()) == pytest.approx(1.0, abs=1e-5)
        assert all(v > 0 for v in w.values()), w
        assert r.actions.shape == (16, 4) and np.isfinite(r.actions).all()
        seen.append([w[n] for n in NAMES])
    assert np.ptp(np.array(seen), axis=0).max() > 1e-3, "the gate ignores the observation"
    assert max(abs(v - 1 / 3) for v in seen[0]) > 0.01, "the gate gives uniform weights"


def test_a_dropped_expert_gets_zero_and_the_rest_match_the_torch_gate(served):
    client, experts, gate = served
    obs = observations(7, depth=False)  # no depth: the point-cloud expert is dropped
    r = client.predict("lg", obs, seed=1)
    assert r.weight_source == "gate"
    assert r.skipped_experts == ["pc"]
    w = r.applied_weights
    assert w["pc"] == 0.0
    assert w["st"] + w["cam"] == pytest.approx(1.0, abs=1e-5)
    ref = reference(experts, gate, obs, [1, 1, 0])
    assert [w["st"], w["cam"], w["pc"]] == pytest.approx(list(ref), abs=1e-4)

    obs = observations(8, cameras=("front", "side"))  # no wrist camera: the rgb expert is dropped
    r = client.predict("lg", obs, seed=1)
    assert r.skipped_experts == ["cam"]
    assert r.applied_weights["cam"] == 0.0
    assert sum(r.applied_weights.values()) == pytest.approx(1.0, abs=1e-5)


def test_request_weights_come_before_the_gate(served):
    client, _, _ = served
    r = client.predict("lg", observations(9), seed=1, weights={"st": 1.0})
    assert r.weight_source == "request" and r.applied_weights["st"] == 1.0
