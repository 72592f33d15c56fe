"""omnid-sim's command line: rollout report, video and frames, render, and its refusals.

Finds the binary in $OMNID_BIN_DIR (default build/bin) and skips when it is not built.
"""
import json
import os
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
SIM = Path(os.environ.get("OMNID_BIN_DIR", REPO / "build" / "bin")) / "omnid-sim"

pytestmark = pytest.mark.skipif(
    not SIM.exists(), reason=f"omnid-sim not built at {SIM} (set OMNID_BIN_DIR)"
)


def run(*args, check=True):
    return subprocess.run([str(SIM), *args], capture_output=True, text=True, timeout=120, check=check)


def test_oracle_rollout_reports_success_interval_length_and_latency(tmp_path):
    out = tmp_path / "r.json"
    video = tmp_path / "first.mp4"
    frames = tmp_path / "first.png"
    printed = run("rollout", "--task", "lift", "--episodes", "4", "--seed", "3", "--oracle",
                  "--parallel", "2", "--json", str(out), "--video", str(video),
                  "--frames", str(frames), "--quiet")
    report = json.loads(out.read_text())
    assert json.loads(printed.stdout)["success_rate"] == report["success_rate"]
    assert report["episodes"] == 4
    assert report["success_rate"] >= 0.75
    lo, hi = report["success_rate_wilson95"]
    assert 0.0 <= lo <= report["success_rate"] <= hi <= 1.0
    assert report["mean_episode_length"] > 5
    assert set(report["latency_ms"]) == {"p50", "p95", "p99"}
    assert report["latency_ms"]["p50"] <= report["latency_ms"]["p99"]
    assert [e["seed"] for e in report["per_episode"]] == [3, 4, 5, 6]
    assert video.stat().st_size > 1000
    assert frames.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_render_writes_a_png_per_variant(tmp_path):
    run("render", "--task", "stack", "--variant", "all", "--out-dir", str(tmp_path), "--seeds", "1")
    names = sorted(p.name for p in tmp_path.glob("*.png"))
    assert names == sorted(f"{v}.png" for v in ("nominal", "background", "lighting", "camera_shift",
                                                 "distractors", "object_color", "depth_noise",
                                                 "dead_depth", "dead_rgb", "mask_noise"))


@pytest.mark.parametrize("args, message", [
    (["rollout", "--task", "lift", "--oracle", "--variant", "fog"], "unknown variant"),
    (["rollout", "--task", "juggle", "--oracle"], "unknown task"),
    (["rollout", "--task", "lift", "--episodes", "many", "--oracle"], "expected an integer"),
    (["rollout", "--task", "lift"], "--oracle or --server"),
    (["rollout", "--task", "lift", "--server", "127.0.0.1:1", "--policy", "p"], "cannot reach omnid-server"),
    (["rollout", "--task", "lift", "--server", "localhost:1", "--policy", "p", "--weights", "a"],
     "name=weight"),
    (["sweep"], "sweep needs --server HOST:PORT"),
    (["ab", "--task", "lift"], "ab needs --server HOST:PORT"),
])
def test_bad_command_lines_exit_2_with_a_reason(args, message):
    r = run(*args, check=False)
    assert r.returncode == 2
    assert message in r.stderr
