"""Training end to end on synthetic demonstrations: outputs, learning, export and resume."""
import csv
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "training"))

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402
import yaml  # noqa: E402

from omnid_train import synth  # noqa: E402
from omnid_train.config import ExpertConfig  # noqa: E402
from omnid_train.export import load_expert  # noqa: E402
from omnid_train.policy import DiffusionPolicy  # noqa: E402
from omnid_train.safetensors_format import load_file_with_metadata  # noqa: E402
from omnid_train.train import main  # noqa: E402

torch.set_num_threads(1)  # small ops: one thread is faster and immune to oversubscription
COMMON = ["--threads", "1", "--no-progress", "--eval-samples", "2"]


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    path = tmp_path_factory.mktemp("data") / "demos.hdf5"
    synth.write(str(path), demos=3, seed=1)
    return str(path)


def losses(out):
    with open(os.path.join(out, "train_log.csv")) as f:
        return [(int(r["step"]), float(r["loss"])) for r in csv.DictReader(f)]


def test_state_run_writes_its_outputs_and_learns(demos, tmp_path):
    out = str(tmp_path / "state")
    main(["--data", demos, "--modality", "state", "--out", out, "--steps", "80", "--batch-size", "32",
          "--lr", "1e-3", "--log-every", "5", "--extra-keys", "object"] + COMMON)
    for name in ("train_log.csv", "loss.png", "checkpoint.pt", "expert.yaml", "weights.safetensors", "eval.json"):
        assert os.path.getsize(os.path.join(out, name)) > 0, name
    with open(os.path.join(out, "expert.yaml")) as f:
        assert yaml.safe_load(f)["inputs"] == [{"kind": "proprio", "name": "proprio", "length": 4},
                                               {"kind": "extra", "name": "object", "length": 3}]
    log = losses(out)
    assert [s for s, _ in log] == list(range(5, 81, 5))
    first, last = np.mean([v for _, v in log[:2]]), np.mean([v for _, v in log[-2:]])
    assert last < 0.6 * first, (first, last)


def test_exported_expert_is_the_ema_network_and_reloads(demos, tmp_path):
    out = str(tmp_path / "state")
    main(["--data", demos, "--modality", "state", "--out", out, "--steps", "6", "--batch-size", "8"] + COMMON)
    with open(os.path.join(out, "expert.yaml")) as f:
        d = yaml.safe_load(f)
    for key in ("plugin", "modality", "cameras", "weights", "weights_prefix", "inputs", "cond_dim", "action_dim",
                "proprio_keys", "horizon", "n_obs_steps", "n_action_steps", "dt", "unet", "lowdim", "schedule",
                "normalization"):
        assert key in d, key
    assert d["plugin"] == "dp_native" and d["modality"] == "state"
    assert d["schedule"]["num_train_timesteps"] == 100 and d["schedule"]["beta_schedule"] == "squaredcos_cap_v2"
    assert d["schedule"]["prediction_type"] == "epsilon" and d["schedule"]["clip_sample"] is True
    assert (d["horizon"], d["n_obs_steps"], d["n_action_steps"], d["dt"]) == (16, 2, 8, 0.1)
    assert d["lowdim"]["extra_keys"] == []  # privileged object state only on request (--extra-keys)
    assert d["inputs"] == [{"kind": "proprio", "name": "proprio", "length": 4}]
    tensors, meta = load_file_with_metadata(os.path.join(out, "weights.safetensors"))
    assert meta["format"] == "omnid-dp-native/1"
    assert all(v.dtype == torch.float32 for v in tensors.values())

    ckpt = torch.load(os.path.join(out, "checkpoint.pt"))
    ema = DiffusionPolicy(ExpertConfig.from_dict(ckpt["config"]))
    ema.load_state_dict(ckpt["ema"]["model"])
    for k, v in ema.state_dict().items():
        assert torch.equal(tensors[k], v), k
    model = load_expert(out)
    assert not model.training
    obs = {"proprio": torch.rand(2, 2, 4)}
    x, t = torch.randn(2, 16, 4), torch.tensor([3, 70])
    with torch.no_grad():
        torch.testing.assert_close(model.predict_epsilon(obs, x, t), ema.eval().predict_epsilon(obs, x, t))


def test_resume_continues_exactly_where_the_run_stopped(demos, tmp_path):
    args = ["--data", demos, "--modality", "rgb", "--steps", "6", "--batch-size", "4", "--log-every", "1"] + COMMON
    straight, split = str(tmp_path / "straight"), str(tmp_path / "split")
    main(args + ["--out", straight])
    assert main(args + ["--out", split, "--stop-at", "3"]) == {"stopped_at": 3}
    assert not os.path.exists(os.path.join(split, "weights.safetensors"))
    main(args + ["--out", split, "--resume"])
    a, _ = load_file_with_metadata(os.path.join(straight, "weights.safetensors"))
    b, _ = load_file_with_metadata(os.path.join(split, "weights.safetensors"))
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k
    assert losses(straight) == losses(split)


@pytest.mark.parametrize("modality", ["pointcloud", "depth"])
def test_point_cloud_experts_train_and_export(demos, tmp_path, modality):
    out = str(tmp_path / modality)
    main(["--data", demos, "--modality", modality, "--out", out, "--steps", "3", "--batch-size", "4",
          "--num-points", "128"] + COMMON)
    with open(os.path.join(out, "expert.yaml")) as f:
        d = yaml.safe_load(f)
    spec = d["inputs"][0]
    assert spec["kind"] == "pointcloud" and spec["num_points"] == 128
    assert spec["camera"] == ("front,side" if modality == "pointcloud" else "front")
    assert len(spec["bounds_min"]) == 3 and "rgb" not in d
    model = load_expert(out)
    with torch.no_grad():
        cond = model.encode({"pointcloud": torch.rand(1, 2, 128, 3), "proprio": torch.rand(1, 2, 4)})
    assert cond.shape == (1, d["cond_dim"])


def test_time_limit_exports_early_and_resume_finishes_the_schedule(demos, tmp_path):
    out = str(tmp_path / "timed")
    args = ["--data", demos, "--modality", "state", "--out", out, "--steps", "12", "--batch-size", "4"] + COMMON
    summary = main(args + ["--time-limit-min", "1e-9"])
    assert summary["steps"] < 12 and summary["total_steps"] == 12
    assert os.path.exists(os.path.join(out, "weights.safetensors"))
    assert main(args + ["--resume"])["steps"] == 12


def test_resume_with_more_steps_is_a_warm_restart(demos, tmp_path):
    """The pipeline's two {steps} stages (2000, then 5000): a finished schedule resumed with a larger --steps goes on
    from its checkpoint on the new cosine schedule, so the LR comes back up from 0 and decays again."""
    out = str(tmp_path / "warm")
    args = ["--data", demos, "--modality", "state", "--out", out, "--batch-size", "4", "--log-every", "1",
            "--warmup-steps", "0"] + COMMON
    assert main(args + ["--steps", "6"])["steps"] == 6
    first = torch.load(os.path.join(out, "checkpoint.pt"))
    assert main(args + ["--steps", "12", "--resume"])["steps"] == 12
    with open(os.path.join(out, "train_log.csv")) as f:
        rows = [(int(r["step"]), float(r["lr"])) for r in csv.DictReader(f)]
    assert [s for s, _ in rows] == list(range(1, 13))  # one log, the first run's rows kept
    lr = dict(rows)
    assert lr[6] == 0.0  # the first schedule ran out
    # the new schedule picks up at step 7 of 12 of its cosine, back up from 0, and decays to 0
    assert lr[7] == pytest.approx(1e-4 * 0.5 * (1 + np.cos(np.pi * 7 / 12)), rel=1e-3)
    assert lr[7] > lr[9] > lr[11] > lr[12] == 0.0
    second = torch.load(os.path.join(out, "checkpoint.pt"))
    assert first["step"] == 6 and second["step"] == 12 and second["args"]["total_steps"] == 12
    with open(os.path.join(out, "expert.yaml")) as f:
        assert yaml.safe_load(f)["training"]["steps"] == 12


def test_refit_normalization_fits_the_new_data_and_keeps_the_weights(demos, tmp_path):
    """--init-from another task's expert keeps its normalization unless --refit-normalization, which
    fits the action and proprio ranges to the new --data (the weights still come from the source)."""
    src = str(tmp_path / "src")
    main(["--data", demos, "--modality", "state", "--out", src, "--steps", "2", "--batch-size", "4"] + COMMON)
    other = str(tmp_path / "other.hdf5")
    synth.write(other, demos=3, seed=7)
    kept, refit, scratch = (str(tmp_path / n) for n in ("kept", "refit", "scratch"))
    base = ["--data", other, "--steps", "1", "--batch-size", "4", "--lr", "0"] + COMMON
    main(base + ["--init-from", src, "--out", kept])
    main(base + ["--init-from", src, "--out", refit, "--refit-normalization"])
    main(base + ["--modality", "state", "--out", scratch])

    def norm(d):
        with open(os.path.join(d, "expert.yaml")) as f:
            y = yaml.safe_load(f)
        return y["normalization"], y["training"]

    (n_src, _), (n_kept, t_kept), (n_refit, t_refit), (n_scratch, _) = map(norm, (src, kept, refit, scratch))
    assert n_kept == n_src and n_src != n_scratch
    assert n_refit == n_scratch
    assert t_refit["refit_normalization"] is True and "refit_normalization" not in t_kept
    # lr 0: the refit run's network is the source's, only its normalization moved
    a, b = load_expert(src).state_dict(), load_expert(refit).state_dict()
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_refit_normalization_needs_init_from(demos, tmp_path):
    with pytest.raises(SystemExit, match="--refit-normalization"):
        main(["--data", demos, "--modality", "state", "--out", str(tmp_path / "x"), "--steps", "1",
              "--refit-normalization"] + COMMON)


def test_action_normalization_from_takes_the_partners_action_range(demos, tmp_path):
    """--action-normalization-from: the action range is the named expert's (the server composes only
    experts that normalize actions alike), the proprio range still the data's."""
    partner = str(tmp_path / "partner")
    main(["--data", demos, "--modality", "state", "--out", partner, "--steps", "1", "--batch-size", "4"] + COMMON)
    other = str(tmp_path / "other.hdf5")
    synth.write(other, demos=3, seed=7)
    out, scratch = str(tmp_path / "out"), str(tmp_path / "scratch")
    base = ["--data", other, "--modality", "state", "--steps", "1", "--batch-size", "4"] + COMMON
    main(base + ["--out", out, "--action-normalization-from", partner])
    main(base + ["--out", scratch])
    y = {}
    for n, d in (("partner", partner), ("out", out), ("scratch", scratch)):
        with open(os.path.join(d, "expert.yaml")) as f:
            y[n] = yaml.safe_load(f)
    assert y["partner"]["normalization"]["action"] != y["scratch"]["normalization"]["action"]
    assert y["out"]["normalization"]["action"] == y["partner"]["normalization"]["action"]
    assert y["out"]["normalization"]["proprio"] == y["scratch"]["normalization"]["proprio"]
    assert y["out"]["training"]["action_normalization_from"] == "partner"
    with pytest.raises(SystemExit, match="--action-normalization-from: no .*expert.yaml"):
        main(base + ["--out", str(tmp_path / "x"), "--action-normalization-from", str(tmp_path / "none")])


def test_init_from_with_the_other_backbone_keeps_the_encoder_and_starts_a_fresh_network(demos, tmp_path):
    """--init-from a U-Net expert with --backbone transformer: the observation encoder and the
    normalization are the source's, the transformer is new (adaLN-Zero: its head starts at zero);
    a consistency student cannot swap its teacher's network."""
    src, out = str(tmp_path / "unet"), str(tmp_path / "dit")
    main(["--data", demos, "--modality", "rgb", "--out", src, "--steps", "2", "--batch-size", "4"] + COMMON)
    main(["--data", demos, "--init-from", src, "--backbone", "transformer", "--n-layer", "2", "--freeze-encoder",
          "--out", out, "--steps", "1", "--batch-size", "4"] + COMMON)
    with open(os.path.join(out, "expert.yaml")) as f:
        y = yaml.safe_load(f)
    with open(os.path.join(src, "expert.yaml")) as f:
        y_src = yaml.safe_load(f)
    assert y["backbone"] == "transformer" and y["transformer"]["n_layer"] == 2
    assert y["normalization"] == y_src["normalization"] and y["training"]["init_from"] == "unet"
    a, b = load_expert(src).state_dict(), load_expert(out).state_dict()
    enc = [k for k in a if k.startswith("obs_encoder.")]
    assert enc and all(torch.equal(a[k], b[k]) for k in enc)  # frozen: still the source's
    assert not any(k.startswith("noise_pred_net.") and k in a for k in b if "blocks." in k)
    assert any(k.startswith("noise_pred_net.blocks.1.") for k in b)
    with pytest.raises(SystemExit, match="keeps its teacher's network"):
        main(["--data", demos, "--objective", "consistency", "--distill-from", src, "--backbone", "transformer",
              "--out", str(tmp_path / "cm"), "--steps", "1"] + COMMON)
