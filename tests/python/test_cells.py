"""python3 -m omnid_train.cells: starts its own server on the shipped models and policies, waits for
SERVING, runs one omnid-sim rollout per (variant, column) on paired seeds, keeps cells that exist;
the presets give docs/results.md's columns."""
import json
import os
import pathlib
import subprocess
import sys
import types

import pytest

from omnid_testing import require_binary

REPO = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "training"))
from omnid_train import cells  # noqa: E402


def run(*args):
    require_binary("omnid-server")
    require_binary("omnid-sim")
    return subprocess.run([sys.executable, "-m", "omnid_train.cells", *args], capture_output=True, text=True,
                          cwd=REPO, timeout=600, env=dict(os.environ, PYTHONPATH=str(REPO / "training")))


def test_custom_columns_run_on_paired_seeds_and_are_kept(tmp_path):
    args = ["custom", "--task", "lift", "--column", "both=gab", "--column", "a_only=gab:ga=1",
            "--variants", "nominal", "--episodes", "2", "--seed", "7", "--out", str(tmp_path), "--no-table"]
    r = run(*args)
    assert r.returncode == 0, r.stdout + r.stderr
    both = json.loads((tmp_path / "nominal" / "both.json").read_text())
    alone = json.loads((tmp_path / "nominal" / "a_only.json").read_text())
    assert [e["seed"] for e in both["per_episode"]] == [e["seed"] for e in alone["per_episode"]] == [7, 8]
    assert alone["mean_applied_weights"]["ga"] == pytest.approx(1.0)
    assert 0 < both["mean_applied_weights"]["ga"] < 1
    assert "[2/2] nominal a_only: " in r.stdout
    again = run(*args)
    assert again.returncode == 0 and again.stdout.count("(kept)") == 2, again.stdout


def test_a_bad_column_is_refused():
    r = run("custom", "--column", "nopolicy", "--out", "/tmp/unused")
    assert r.returncode != 0 and "NAME=POLICY[:WEIGHTS]" in r.stderr


def ns(**kw):
    d = dict(task="lift", seed=20000, weights=["0.25", "0.5"], expert=None, partner=None, folder=None, model=None, policy_file=None,
             family="cm", column=None)
    d.update(kw)
    return types.SimpleNamespace(**d)


def test_the_presets_give_the_results_tables_columns(tmp_path):
    (tmp_path / "extra").mkdir()
    cols, variants, out, _, _ = cells.preset(ns(preset="results"), tmp_path)
    assert cols[-2:] == [("composed", "lift", ""), ("gated", "lift_gated", "")]
    assert ("lift_pc", "lift", "lift_pc=1") in cols and len(variants) == 7
    cols, _, out, _, _ = cells.preset(ns(preset="bev-sweep"), tmp_path)
    assert cols == [("composed_bev_w0.25", "lift_bev", "lift_bev=0.25,lift_rgb=0.75"),
                    ("composed_bev_w0.5", "lift_bev", "lift_bev=0.5,lift_rgb=0.5")]
    cols, variants, _, _, _ = cells.preset(ns(preset="mask", task="stack", expert="stack_mask_pad"), tmp_path)
    assert [c[0] for c in cols] == ["stack_mask_pad", "composed_mask", "gated_mask"] and "mask_noise" in variants
    cols, _, out, _, _ = cells.preset(ns(preset="fewstep", family="dit_cm", seed=30000), tmp_path)
    assert out == "docs/results/lift_fewstep/seed30000" and cols[2] == ("lift_rgb_dit_cm", "lift_dit_cm", "lift_rgb=1")
