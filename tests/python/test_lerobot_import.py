"""omnid_train.import_lerobot on LeRobot-style checkpoints built here (lerobot_reference.py): the
imported module's conditioning and noise prediction equal the reference forward of the same
weights, for each statistics layout and config.json style; fields it cannot honour are refused
naming them; and an imported expert composed with a native one serves over gRPC.

(The C++ side, the same checkpoints through the torchscript plugin, is torchscript.* in ctest.)
"""
import json
import os
import pathlib
import subprocess
import sys

import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchvision")

from omnid_testing import BUILD, REPO, Server, require_binary  # noqa: E402

sys.path.insert(0, str(REPO / "training"))
import lerobot_reference as lr  # noqa: E402
from omnid_train import import_lerobot  # noqa: E402

torch.set_num_threads(2)
MODES = {"VISUAL": "MEAN_STD", "STATE": "MIN_MAX", "ACTION": "MIN_MAX"}


def checkpoint(tmp_path, cameras=("top",), layout="legacy", style="features", env_dim=0, modes=None, seed=0,
               **edits):
    ck = lr.Checkpoint(lr.small_config(**edits), list(cameras), state_dim=4, env_dim=env_dim, action_dim=4,
                       image_shape=(3, 48, 48), modes=dict(modes or MODES), seed=seed)
    path = tmp_path / f"ck_{layout}_{style}"
    ck.save(str(path), layout, style)
    return ck, path


def compare(ck, out, layout):
    import yaml

    meta = yaml.safe_load((out / "expert.yaml").read_text())
    m = torch.jit.load(str(out / "model.pt"))
    obs, x_t, t = lr.reference_inputs(ck, meta["cameras"], batch=2, seed=5)
    cond, eps = ck.reference(obs, meta["cameras"], x_t, t, layout == "processor")
    with torch.no_grad():
        c = m.encode(obs)
        e = m.predict(x_t, t, c)
    return (c - cond).abs().max().item(), (e - eps).abs().max().item(), meta


@pytest.mark.parametrize("layout,style", [("legacy", "features"), ("processor", "features"), ("legacy", "shapes")])
def test_the_imported_expert_equals_the_reference_forward(tmp_path, layout, style):
    ck, path = checkpoint(tmp_path, cameras=("top", "wrist"), layout=layout, style=style)
    out = tmp_path / "out"
    import_lerobot.import_checkpoint(str(path), str(out), {"observation.images.top": "front"}, ["eef_pos", "gripper"])
    cond_err, eps_err, meta = compare(ck, out, layout)
    assert cond_err < 1e-4 and eps_err < 1e-4, (cond_err, eps_err)
    assert meta["cameras"] == ["front", "wrist"]
    assert meta["observation_mapping"]["observation.images.top"] == {"camera": "front"}
    assert meta["observation_mapping"]["observation.state"] == {"proprio": ["eef_pos", "gripper"]}
    assert meta["source"]["statistics"] == layout
    # MIN_MAX actions: the server's min / max are LeRobot's.
    assert meta["normalization"]["action"]["min"] == pytest.approx(ck.stats["action"]["min"].tolist())
    # The U-Net's 1-D convolutions are matrix products (they batch); the reference's are nn.Conv1d.
    assert meta["source"]["unet_convolutions"].endswith("as matrix products")


def test_the_unets_convolutions_as_matrix_products_equal_libtorchs():
    from torch import nn

    from omnid_train.export_torchscript import GemmConv1d, gemm_convolutions

    torch.manual_seed(0)
    for cin, cout, k, stride, pad, bias in [(6, 10, 5, 1, 2, True), (8, 8, 3, 2, 1, True), (7, 3, 1, 1, 0, False)]:
        conv = nn.Conv1d(cin, cout, k, stride=stride, padding=pad, bias=bias)
        gemm = GemmConv1d(conv)
        for batch, length in [(1, 16), (3, 8), (2, 5)]:
            x = torch.randn(batch, cin, length)
            with torch.no_grad():
                torch.testing.assert_close(gemm(x), conv(x), rtol=0, atol=1e-5)
    # only what it computes is replaced: grouped and dilated convolutions stay
    net = nn.Sequential(nn.Conv1d(4, 4, 3, padding=1), nn.Conv1d(4, 4, 3, padding=1, groups=2),
                        nn.Sequential(nn.Conv1d(4, 4, 3, padding=2, dilation=2), nn.Conv1d(4, 2, 1)))
    assert gemm_convolutions(net) == 2
    assert [type(m).__name__ for m in (net[0], net[1], net[2][0], net[2][1])] == \
        ["GemmConv1d", "Conv1d", "Conv1d", "GemmConv1d"]


def test_mean_std_actions_become_the_equivalent_min_max(tmp_path):
    ck, path = checkpoint(tmp_path, cameras=(), layout="processor",
                          modes={"STATE": "MEAN_STD", "ACTION": "MEAN_STD"})
    out = tmp_path / "out"
    import_lerobot.import_checkpoint(str(path), str(out))
    cond_err, eps_err, meta = compare(ck, out, "processor")
    assert cond_err < 1e-4 and eps_err < 1e-4
    st = ck.stats["action"]
    a = meta["normalization"]["action"]
    # x = (x_norm + 1) / 2 (max - min) + min is LeRobot's x_norm * std + mean.
    assert a["min"] == pytest.approx((st["mean"] - st["std"]).tolist(), abs=1e-6)
    assert a["max"] == pytest.approx((st["mean"] + st["std"]).tolist(), abs=1e-6)
    assert meta["modality"] == "state" and meta["inputs"] == [{"kind": "proprio", "name": "proprio", "length": 4}]


def edit_config(path, **kw):
    cfg = json.loads((path / "config.json").read_text())
    cfg.update(kw)
    (path / "config.json").write_text(json.dumps(cfg))


@pytest.mark.parametrize("edit,field", [
    ({"vision_backbone": "efficientnet_b0"}, "vision_backbone"),
    ({"pretrained_backbone_weights": "ResNet18_Weights.IMAGENET1K_V1"}, "use_group_norm"),
    ({"prediction_type": "v_prediction"}, "prediction_type"),
    ({"noise_scheduler_type": "DPMSolver"}, "noise_scheduler_type"),
    ({"beta_schedule": "sigmoid"}, "beta_schedule"),
    ({"type": "act"}, "type"),
    ({"normalization_mapping": {"VISUAL": "MEAN_STD", "STATE": "QUANTILES", "ACTION": "MIN_MAX"}},
     "normalization_mapping.STATE"),
    ({"crop_shape": [64, 64]}, "crop_shape"),
    ({"resize_shape": [96, 96]}, "resize_shape"),
])
def test_a_field_it_cannot_honour_is_refused_naming_it(tmp_path, edit, field):
    _, path = checkpoint(tmp_path, cameras=("top",))
    edit_config(path, **edit)
    with pytest.raises(ValueError) as e:
        import_lerobot.import_checkpoint(str(path), str(tmp_path / "out"))
    assert str(e.value).startswith(field), str(e.value)
    assert not (tmp_path / "out" / "model.pt").exists()


def test_missing_statistics_and_unknown_tensors_are_refused(tmp_path):
    from omnid_train.safetensors_format import load_file_with_metadata, save_file

    _, path = checkpoint(tmp_path, cameras=())
    tensors, meta = load_file_with_metadata(str(path / "model.safetensors"))
    # LeRobot initializes statistics buffers to inf when a policy is saved without a dataset.
    bad = dict(tensors)
    bad["normalize_inputs.buffer_observation_state.min"] = torch.full((4,), float("inf"))
    save_file(bad, str(path / "model.safetensors"), metadata=meta)
    with pytest.raises(ValueError, match="observation.state.*not finite"):
        import_lerobot.import_checkpoint(str(path), str(tmp_path / "out"))
    bad = dict(tensors)
    bad["diffusion.some_head.weight"] = torch.zeros(3)
    save_file(bad, str(path / "model.safetensors"), metadata=meta)
    with pytest.raises(ValueError, match="cannot map: diffusion.some_head.weight"):
        import_lerobot.import_checkpoint(str(path), str(tmp_path / "out"))
    bad = dict(tensors)
    del bad["diffusion.unet.mid_modules.0.conv1.block.0.weight"]
    save_file(bad, str(path / "model.safetensors"), metadata=meta)
    with pytest.raises(ValueError, match="diffusion.unet.*missing"):
        import_lerobot.import_checkpoint(str(path), str(tmp_path / "out"))


def test_the_command_line_reports_a_refusal_and_exits_non_zero(tmp_path):
    _, path = checkpoint(tmp_path, cameras=())
    edit_config(path, prediction_type="v_prediction")
    env = dict(os.environ, PYTHONPATH=str(REPO / "training"))
    r = subprocess.run([sys.executable, "-m", "omnid_train.import_lerobot", str(path), str(tmp_path / "out")],
                       capture_output=True, text=True, env=env)
    assert r.returncode == 1
    assert "import_lerobot: prediction_type" in r.stderr


def lift_action_stats():
    import yaml

    d = yaml.safe_load((REPO / "config" / "models" / "lift_pc" / "expert.yaml").read_text())
    return d["normalization"]["action"]


def serve(tmp, models, policies):
    """omnid-server on loopback with the built plugins, `models` and `policies`, metrics on."""
    cfg = tmp / "server.yaml"
    cfg.write_text(f"listen: 127.0.0.1:0\nmetrics_listen: 127.0.0.1:0\nplugin_dirs: [{BUILD / 'plugins'}]\n"
                   f"model_repository: {models}\npolicies: [{', '.join(str(p) for p in policies)}]\n")
    return Server(cfg)


@pytest.fixture(scope="module")
def composed_server(tmp_path_factory):
    """omnid-server with a policy composing an imported LeRobot expert (front and wrist RGB) with
    the shipped native lift_pc, whose action statistics the checkpoint shares."""
    require_binary("omnid-server")
    if not (REPO / "config" / "models" / "lift_pc" / "weights.safetensors").exists():
        pytest.skip("no shipped lift_pc")
    if not (BUILD / "plugins" / "libomnid_torchscript.so").exists():
        pytest.skip("torchscript plugin not built")
    tmp = tmp_path_factory.mktemp("lerobot_composed")
    ck = lr.Checkpoint(lr.small_config(), ["top", "wrist"], state_dim=4, env_dim=0, action_dim=4,
                       image_shape=(3, 48, 48), modes=MODES, seed=3)
    st = lift_action_stats()
    ck.stats["action"]["min"] = torch.tensor(st["min"])
    ck.stats["action"]["max"] = torch.tensor(st["max"])
    ck.save(str(tmp / "ckpt"), "processor", "features")
    models = tmp / "models"
    models.mkdir()
    os.symlink(REPO / "config" / "models" / "lift_pc", models / "lift_pc")
    env = dict(os.environ, PYTHONPATH=str(REPO / "training"))
    r = subprocess.run([sys.executable, "-m", "omnid_train.import_lerobot", str(tmp / "ckpt"),
                        str(models / "lerobot_rgb"), "--camera", "top=front", "--proprio-keys", "eef_pos,gripper"],
                       capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stderr
    (tmp / "mixed.yaml").write_text(
        "name: mixed\nexperts: [lerobot_rgb, lift_pc]\nweights: {lerobot_rgb: 0.5, lift_pc: 0.5}\n"
        "sampler: {kind: ddim, steps: 10}\ncomposition: convex\n")
    server = serve(tmp, models, [tmp / "mixed.yaml"])
    yield server
    server.stop()


def observation(rng):
    import numpy as np

    views = {}
    for cam in ("front", "wrist", "side"):
        views[cam] = {"rgb": rng.integers(0, 256, (84, 84, 3), dtype=np.uint8),
                      "depth": rng.uniform(0.2, 0.5, (84, 84)).astype(np.float32),
                      "intrinsics": [80.0, 80.0, 41.5, 41.5], "extrinsics": np.eye(4)}
    return {"proprio": rng.uniform(-0.1, 0.1, 4), "views": views}


def test_an_imported_expert_composes_with_a_native_one_over_grpc(composed_server):
    import numpy as np

    c = composed_server.client()
    d = c.describe("mixed")
    assert [e["name"] for e in d["experts"]] == ["lerobot_rgb", "lift_pc"]
    rng = np.random.default_rng(0)
    obs = [observation(rng), observation(rng)]
    mixed = c.predict("mixed", obs, seed=7)
    alone = {e: c.predict("mixed", obs, seed=7, weights={e: 1.0}) for e in ("lerobot_rgb", "lift_pc")}
    assert mixed.applied_weights == pytest.approx({"lerobot_rgb": 0.5, "lift_pc": 0.5})
    assert mixed.actions.shape == (16, 4) and np.isfinite(mixed.actions).all()
    for r in alone.values():
        assert np.abs(r.actions - mixed.actions).max() > 1e-3
    assert np.abs(alone["lerobot_rgb"].actions - alone["lift_pc"].actions).max() > 1e-3
    # Same seed, same request: the same chunk.
    again = c.predict("mixed", obs, seed=7)
    assert np.array_equal(again.actions, mixed.actions)


@pytest.fixture(scope="module")
def exported_server(tmp_path_factory):
    """omnid-server with the shipped lift policy's two camera experts served by dp_native, and the
    same policy with lift_rgb exported to torchscript (omnid_train.export_torchscript)."""
    require_binary("omnid-server")
    models_src = REPO / "config" / "models"
    if not all((models_src / e / "weights.safetensors").exists() for e in ("lift_rgb", "lift_pc")):
        pytest.skip("no shipped lift experts")
    if not (BUILD / "plugins" / "libomnid_torchscript.so").exists():
        pytest.skip("torchscript plugin not built")
    tmp = tmp_path_factory.mktemp("exported")
    models = tmp / "models"
    models.mkdir()
    for e in ("lift_rgb", "lift_pc"):
        os.symlink(models_src / e, models / e)
    env = dict(os.environ, PYTHONPATH=str(REPO / "training"))
    r = subprocess.run([sys.executable, "-m", "omnid_train.export_torchscript", str(models_src / "lift_rgb"),
                        str(models / "lift_rgb_ts")], capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stderr
    for name, rgb in (("native", "lift_rgb"), ("exported", "lift_rgb_ts")):
        (tmp / f"{name}.yaml").write_text(
            f"name: {name}\nexperts:\n  - {{name: lift_rgb, model: {rgb}}}\n  - {{name: lift_pc, model: lift_pc}}\n"
            "weights: {lift_rgb: 0.6, lift_pc: 0.4}\nsampler: {kind: ddim, steps: 10}\ncomposition: convex\n")
    server = serve(tmp, models, [tmp / "native.yaml", tmp / "exported.yaml"])
    yield server
    server.stop()


def test_an_exported_expert_serves_dp_natives_chunks_over_grpc(exported_server):
    import numpy as np

    c = exported_server.client()
    rng = np.random.default_rng(1)
    worst = 0.0
    for seed in range(4):
        obs = [observation(rng), observation(rng)]
        a = c.predict("native", obs, seed=seed).actions
        b = c.predict("exported", obs, seed=seed).actions
        worst = max(worst, float(np.abs(a - b).max()))
    assert worst < 1e-4, worst


def test_an_exported_expert_encodes_each_frame_once_in_a_session_and_matches(exported_server):
    """StreamPredict sessions send one new frame a request; the server keeps each session's frame
    features (the export has frame_dim) and the chunks still equal dp_native's."""
    import numpy as np

    c = exported_server.client()
    rng = np.random.default_rng(2)
    frames = [observation(rng) for _ in range(5)]
    chunks = {}
    for policy in ("native", "exported"):
        hits = exported_server.metric("omnid_frame_cache_total", result="hit")
        with c.session(policy, robot_id=f"robot-{policy}") as s:
            chunks[policy] = [s.predict(f, seed=10 + i).actions for i, f in enumerate(frames)]
        # Requests 2-5 each reuse the previous frame's features.
        assert exported_server.metric("omnid_frame_cache_total", result="hit") - hits >= 4, policy
    worst = max(float(np.abs(a - b).max()) for a, b in zip(chunks["native"], chunks["exported"]))
    assert worst < 1e-4, worst
    assert float(np.abs(chunks["exported"][0] - chunks["exported"][1]).max()) > 1e-3
