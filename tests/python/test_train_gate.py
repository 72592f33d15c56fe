"""omnid_train.gate: a learned gate trained for a few steps over frozen fixture experts on synthetic
demos under two "variants" (two seeds of the synthetic generator). One expert predicts zero noise,
the other large junk, so the uniform mix is poor and the gate must learn to shift the weight."""
from __future__ import annotations

import csv
import json
import os
import subprocess
import sys

import pytest

from omnid_testing import REPO

torch = pytest.importorskip("torch")
pytest.importorskip("h5py")
sys.path.insert(0, str(REPO / "training"))

from omnid_train.export import save_expert  # noqa: E402
from omnid_train.fixtures import small_expert  # noqa: E402
from omnid_train.gate import LearnedGate, load_gate  # noqa: E402
from omnid_train.safetensors_format import load_file_with_metadata  # noqa: E402

PY = "/usr/bin/python3" if os.path.exists("/usr/bin/python3") else sys.executable


def run(*args, timeout=120):
    env = dict(os.environ, PYTHONPATH=str(REPO / "training"))
    p = subprocess.run([PY, "-m", *args], env=env, capture_output=True, text=True, timeout=timeout)
    assert p.returncode == 0, p.stdout + p.stderr
    return p


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    d = tmp_path_factory.mktemp("gate_train")
    data = []
    for seed in (0, 1):
        f = d / f"demos_{seed}.hdf5"
        run("omnid_train.synth", "--out", str(f), "--demos", "2", "--seed", str(seed))
        data.append(str(f))
    good = small_expert("state", seed=0)
    with torch.no_grad():  # predicts eps = 0: MSE 1 to the true noise
        good.noise_pred_net.final_conv[1].weight.zero_()
        good.noise_pred_net.final_conv[1].bias.zero_()
    bad = small_expert("state", seed=1)
    with torch.no_grad():  # large junk
        bad.noise_pred_net.final_conv[1].weight.mul_(40.0)
        bad.noise_pred_net.final_conv[1].bias.fill_(1.5)
    save_expert(good, str(d / "good"))
    save_expert(bad, str(d / "bad"))
    return d, data


def train(d, data, out, *extra):
    return run("omnid_train.gate", "--experts", f"{d / 'good'},{d / 'bad'}", "--names", "good,bad",
               "--data", ",".join(data), "--out", str(out), "--batch-size", "32", "--stats-windows", "64",
               "--eval-windows", "32", "--log-every", "5", "--threads", "1", "--lr", "3e-3", *extra)


def test_training_writes_the_gate_and_the_loss_goes_down(setup):
    d, data = setup
    out = d / "gate"
    # No drop-out here: with it, rows that lose the good expert keep the bad one's loss.
    p = train(d, data, out, "--steps", "100", "--seed", "3", "--drop-prob", "0")
    assert "gate" in p.stderr  # tqdm progress bar
    for name in ("gate.yaml", "weights.safetensors", "train_log.csv", "loss.png", "eval.json", "checkpoint.pt"):
        assert (out / name).exists(), name
    assert (out / "loss.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    rows = list(csv.DictReader(open(out / "train_log.csv")))
    assert list(rows[0]) == ["step", "loss", "uniform_loss", "w_good", "w_bad", "elapsed_s"]
    assert [int(r["step"]) for r in rows] == list(range(5, 101, 5))
    first, last = float(rows[0]["loss"]), float(rows[-1]["loss"])
    assert last < 0.2 * first, (first, last)
    assert last < 0.2 * float(rows[-1]["uniform_loss"])
    assert float(rows[-1]["w_good"]) > 0.9

    import yaml
    cfg = yaml.safe_load(open(out / "gate.yaml"))
    assert cfg["plugin"] == "gate_learned" and cfg["hidden"] == [64, 64] and cfg["temperature"] == 1.0
    assert [e["name"] for e in cfg["experts"]] == ["good", "bad"]
    assert [e["feature_dim"] for e in cfg["experts"]] == [32, 32]  # each expert.yaml's cond_dim
    tensors, meta = load_file_with_metadata(str(out / "weights.safetensors"))
    assert meta["format"] == "omnid-gate-learned/1"
    assert set(tensors) == {"input_mean", "input_std", "layers.0.weight", "layers.0.bias", "layers.1.weight",
                            "layers.1.bias", "layers.2.weight", "layers.2.bias"}
    assert tensors["layers.0.weight"].shape == (64, 32 + 32 + 2)

    ev = json.load(open(out / "eval.json"))["eval"]
    for v in ev.values():
        assert v["gated_loss"] < v["uniform_loss"]
        assert v["mean_weights"]["good"] > 0.9


def test_resume_continues_the_log_and_a_dropped_expert_gets_zero(setup):
    d, data = setup
    out = d / "gate_resume"
    train(d, data, out, "--steps", "20", "--no-progress", "--eval-windows", "0")
    train(d, data, out, "--steps", "30", "--no-progress", "--eval-windows", "0", "--resume")
    steps = [int(r["step"]) for r in csv.DictReader(open(out / "train_log.csv"))]
    assert steps == [5, 10, 15, 20, 25, 30]

    gate, names = load_gate(str(out))
    assert isinstance(gate, LearnedGate) and names == ["good", "bad"]
    f = [torch.randn(4, 32), torch.randn(4, 32)]
    w = gate(f, torch.tensor([[1.0, 1.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]]))
    assert torch.allclose(w.sum(1), torch.ones(4))
    assert w[1].tolist() == [1.0, 0.0] and w[2].tolist() == [0.0, 1.0]
