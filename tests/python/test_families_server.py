"""The few-step families, per-frame encoding, BEV and mask experts through the real server.

Experts are omnid_train's small seeded parity experts (random weights) served by dp_native, so
these tests need torch (Debian's python3-torch) and skip without it.
"""
from __future__ import annotations

import sys

import numpy as np
import pytest

from omnid_testing import REPO, Server, write_config

sys.path.insert(0, str(REPO / "training"))

grpc = pytest.importorskip("grpc")
torch = pytest.importorskip("torch")


@pytest.fixture(scope="module")
def experts(tmp_path_factory):
    from omnid_train import fixtures
    from omnid_train.export import save_expert

    root = tmp_path_factory.mktemp("models")
    for name, modality, family in [("rgb", "rgb", "ddpm"), ("rgb_cm", "rgb", "consistency"),
                                   ("pc_edm", "pointcloud", "edm"), ("bev", "bev", "ddpm")]:
        model = fixtures.small_expert(modality, seed=3)
        model.cfg.family.family = family
        save_expert(model, str(root / name), {"note": "random test expert"})
    def random_rgb(name, seed, **rgb):  # a small rgb expert with these rgb settings, random weights
        cfg = fixtures.small_expert("rgb", seed=seed).cfg
        for k, v in rgb.items():
            setattr(cfg.rgb, k, v)
        torch.manual_seed(seed)
        model = fixtures.DiffusionPolicy(cfg)
        with torch.no_grad():
            for p in model.parameters():
                p.add_(torch.randn_like(p) * 0.05)
        save_expert(model.eval(), str(root / name), {"note": "random test expert"})

    random_rgb("rgb_mask", 4, mask_labels=2)
    # maps 20 (84 -> 80 crop) and 40 (168 -> 160)
    random_rgb("rgb_dual", 5, hires_factor=2, hires_widths=[8, 8], crop_height=80, crop_width=80)
    pol = tmp_path_factory.mktemp("policies")
    (pol / "dual.yaml").write_text("name: dual\nexperts: [rgb_dual, rgb]\nweights: {rgb_dual: 0.5, rgb: 0.5}\n"
                                   "sampler: {kind: ddim, steps: 2}\n")
    (pol / "mask.yaml").write_text("name: mask\nexperts: [rgb_mask, rgb]\nweights: {rgb_mask: 0.5, rgb: 0.5}\n"
                                   "sampler: {kind: ddim, steps: 4}\n")
    (pol / "rgb.yaml").write_text("name: rgb\nexperts: [rgb]\nsampler: {kind: ddim, steps: 4}\n")
    (pol / "cm.yaml").write_text("name: cm\nexperts: [rgb_cm, pc_edm]\nweights: {rgb_cm: 0.5, pc_edm: 0.5}\n"
                                 "sampler: {kind: consistency, steps: 2}\n")
    (pol / "bev.yaml").write_text("name: bev\nexperts: [bev]\nsampler: {kind: ddim, steps: 4}\n")
    return root, pol


@pytest.fixture(scope="module")
def server(experts, tmp_path_factory):
    root, pol = experts
    cfg = write_config(tmp_path_factory.mktemp("server"), [str(pol)], model_repository=root)
    s = Server(cfg)
    yield s
    assert s.stop() == 0, s.output()


@pytest.fixture(scope="module")
def client(server):
    c = server.client()
    yield c
    c.close()


def look_at(eye, target=(0.0, 0.0, 0.06)):
    from omnid_train.fixtures import look_at as la
    return la(eye, target).numpy().astype(np.float32)


def frame(k: int, cameras=("front", "wrist"), extrinsics=None, intrinsics=None):
    rng = np.random.default_rng(k)
    views = {}
    for cam in cameras:
        views[cam] = dict(rgb=rng.integers(0, 256, (84, 84, 3), dtype=np.uint8),
                          depth=np.full((84, 84), 0.7, np.float32),
                          intrinsics=intrinsics or [101.4, 101.4, 41.5, 41.5],
                          extrinsics=extrinsics if extrinsics is not None else
                          look_at({"front": (0.72, 0, 0.52), "side": (0.05, -0.72, 0.52),
                                   "wrist": (0.02, 0, 0.45)}[cam]))
    return dict(proprio=rng.uniform(-0.2, 0.2, 4).astype(np.float32), views=views)


def test_a_session_encodes_each_frame_once_with_the_same_results(server, client):
    """StreamPredict keeps each frame's features: a session of 6 frames gives the same chunks as
    unary calls with the whole history, while encoding 6 frames instead of 12."""
    frames = [frame(k) for k in range(6)]
    hits0 = server.metric("omnid_frame_cache_total", result="hit")
    with client.session("rgb", robot_id="fc", episode_id="e", seed=5) as s:
        streamed = [s.predict(f).actions for f in frames]
    history = [frames[0]] + frames  # the session pads the first request with its oldest frame
    for k in range(6):
        unary = client.predict("rgb", history[k:k + 2], seed=5).actions
        np.testing.assert_array_equal(streamed[k], unary)
    hits = server.metric("omnid_frame_cache_total", result="hit") - hits0
    misses = server.metric("omnid_frame_cache_total", result="miss")
    assert hits == 5, hits  # every later request reuses its older frame
    assert misses == 6, misses  # each frame encoded once (the first request's pad is its one frame)


def test_consistency_and_edm_experts_compose_over_grpc(client):
    r = client.predict("cm", [frame(1, ("front", "side", "wrist"))] * 2, seed=3)
    assert r.actions.shape == (16, 4) and np.isfinite(r.actions).all()
    d = client.describe("cm")
    assert d["family"] == "consistency"
    assert {e["name"]: e["family"] for e in d["experts"]} == {"rgb_cm": "consistency", "pc_edm": "edm"}
    one = client.predict("cm", [frame(1, ("front", "side", "wrist"))] * 2, seed=3,
                         sampler=dict(kind="consistency", sigmas=[80.0]))
    assert not np.array_equal(one.actions, r.actions)
    with pytest.raises(grpc.RpcError) as e:
        client.predict("cm", [frame(1, ("front", "side", "wrist"))] * 2, sampler=dict(kind="ddim", steps=5))
    assert e.value.code() == grpc.StatusCode.INVALID_ARGUMENT
    assert 'sampler.kind: "ddim" does not sample consistency experts' in e.value.details()
    with pytest.raises(grpc.RpcError) as e:
        client.predict("cm", [frame(1, ("front", "side", "wrist"))] * 2,
                       sampler=dict(kind="consistency", sigmas=[1.0, 5.0]))
    assert "sampler.sigmas: the chain must decrease" in e.value.details()


def test_a_bev_expert_reads_every_view_with_its_camera(client):
    obs = [frame(k, ("front", "side", "wrist")) for k in range(2)]
    r = client.predict("bev", obs, seed=1)
    assert r.actions.shape == (16, 4)
    cams = {c["name"]: c for c in client.describe("bev")["cameras"]}
    assert set(cams) == {"front", "side", "wrist"} and all(c["intrinsics"] for c in cams.values())
    # The same images seen from other poses give another chunk: the poses come from the request.
    moved = [frame(k, ("front", "side", "wrist")) for k in range(2)]
    for o in moved:
        o["views"]["front"]["extrinsics"] = look_at((0.70, 0.03, 0.50))
    assert not np.array_equal(client.predict("bev", moved, seed=1).actions, r.actions)


@pytest.mark.parametrize("case", ["no_intrinsics", "not_orthonormal", "last_row"])
def test_a_bev_view_with_bad_camera_parameters_is_invalid_argument(client, case):
    obs = [frame(k, ("front", "side", "wrist")) for k in range(2)]
    v = obs[1]["views"]["side"]
    if case == "no_intrinsics":
        v.pop("intrinsics")
        want = 'observations[1].views["side"].intrinsics: required by \'bev\''
    elif case == "not_orthonormal":
        e = v["extrinsics"].copy()
        e[:3, :3] *= 1.01
        v["extrinsics"] = e
        want = 'observations[1].views["side"].extrinsics: the rotation is not orthonormal'
    else:
        e = v["extrinsics"].copy()
        e[3, 0] = 0.5
        v["extrinsics"] = e
        want = 'observations[1].views["side"].extrinsics: the last row must be 0 0 0 1'
    with pytest.raises(grpc.RpcError) as err:
        client.predict("bev", obs, seed=1)
    assert err.value.code() == grpc.StatusCode.INVALID_ARGUMENT
    assert want in err.value.details(), err.value.details()
    assert client.health() == "SERVING"


def masked(obs, label_of=lambda r, c: 1 if r < 40 else 2 if c > 60 else 0, encoding=None):
    """The frames with a mask in every view."""
    rows, cols = np.mgrid[0:84, 0:84]
    m = np.vectorize(label_of)(rows, cols).astype(np.uint8)
    out = []
    for o in obs:
        o = dict(o, views={k: dict(v, mask=m) for k, v in o["views"].items()})
        out.append(o)
    return out


def test_a_mask_expert_reads_the_masks_and_is_dropped_without_them(client):
    d = client.describe("mask")
    cams = {(c["name"], c["mask"]) for e in d["experts"] if e["name"] == "rgb_mask" for c in e["cameras"]}
    assert cams == {("front", False), ("front", True), ("wrist", False), ("wrist", True)}
    assert all(c["mask"] for c in d["cameras"] if c["name"] in ("front", "wrist"))
    obs = [frame(1), frame(2)]
    r = client.predict("mask", masked(obs), seed=2)
    assert r.skipped_experts == [] and r.applied_weights == {"rgb_mask": 0.5, "rgb": 0.5}
    # The masks reach the expert: other labels give another chunk, the PNG encoding the same one.
    other = client.predict("mask", masked(obs, lambda r, c: 2 if r < 40 else 0), seed=2)
    assert not np.array_equal(other.actions, r.actions)
    png = client.predict("mask", masked(obs), seed=2, image_encoding="png")
    np.testing.assert_array_equal(png.actions, r.actions)
    # Without masks (a client that has no detector) the mask expert is dropped, the rest renormalized.
    bare = client.predict("mask", obs, seed=2)
    assert bare.skipped_experts == ["rgb_mask"] and bare.applied_weights == {"rgb": 1.0, "rgb_mask": 0.0}
    alone = client.predict("mask", obs, seed=2, weights={"rgb": 1.0})
    np.testing.assert_array_equal(bare.actions, alone.actions)


def test_a_mask_of_another_size_is_invalid_argument_naming_the_field(client):
    obs = masked([frame(1), frame(2)])
    obs[1]["views"]["wrist"]["mask"] = np.zeros((42, 42), np.uint8)
    with pytest.raises(grpc.RpcError) as e:
        client.predict("mask", obs, seed=1)
    assert e.value.code() == grpc.StatusCode.INVALID_ARGUMENT
    assert 'observations[1].views["wrist"].mask: expected 84x84 (the size of rgb), got 42x42' in e.value.details()


def sim_rollout(server, tmp_path, policy, *args):
    import json
    import subprocess

    from omnid_testing import require_binary
    out = tmp_path / f"{policy}.json"
    p = subprocess.run([str(require_binary("omnid-sim")), "rollout", "--task", "stack", "--episodes", "1",
                        "--quiet", "--seed", "4", "--server", server.address, "--policy", policy,
                        "--json", str(out), *args], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    r = json.loads(out.read_text())
    assert r["errors"] == 0 and r["requests"] >= 1, r
    return r


def test_omnid_sim_renders_the_masks_a_policy_reads(server, tmp_path):
    # No --masks: DescribePolicy says rgb_mask reads them, so omnid-sim renders and sends them
    # and the expert keeps its weight in every chunk.
    r = sim_rollout(server, tmp_path, "mask", "--sampler", "ddim:2")
    assert r["mean_applied_weights"] == {"rgb_mask": 0.5, "rgb": 0.5}


def test_omnid_sim_renders_a_dual_resolution_experts_camera_at_its_size(server, client, tmp_path):
    d = client.describe("dual")
    sizes = {(c["name"], c["width"]) for e in d["experts"] if e["name"] == "rgb_dual" for c in e["cameras"]}
    assert sizes == {("front", 84), ("front", 168), ("wrist", 84), ("wrist", 168)}
    assert {c["name"]: c["width"] for c in d["cameras"]} == {"front": 168, "wrist": 168}
    r = sim_rollout(server, tmp_path, "dual")
    assert r["mean_applied_weights"] == {"rgb_dual": 0.5, "rgb": 0.5}
