"""omnid_train.success_curve: closed-loop success against training steps from cells JSONs
(docs/results.md, stack_mask_mixed_drop's curve)."""
from __future__ import annotations

import json
import sys

from omnid_testing import REPO

sys.path.insert(0, str(REPO / "training"))

from omnid_train import success_curve  # noqa: E402


def cell(path, successes, episodes=50):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"successes": successes, "episodes": episodes}))


def test_the_table_and_picture_follow_the_points_and_skip_missing_cells(tmp_path, capsys):
    cell(tmp_path / "a" / "nominal" / "x.json", 12)
    cell(tmp_path / "b" / "nominal" / "y.json", 30)
    cell(tmp_path / "b" / "background" / "y.json", 25)
    out = tmp_path / "curve.png"
    success_curve.main(["--name", "x", "--point", f"3000={tmp_path}/b/{{variant}}/y.json",
                        "--point", f"1000={tmp_path}/a/{{variant}}/x.json",
                        "--variants", "nominal,background", "--line", "best=36", "--out", str(out)])
    text = capsys.readouterr().out
    assert "| 1000 | 12/50 | - |" in text  # sorted by step; the missing background cell is a dash
    assert "| 3000 | 30/50 | 25/50 |" in text
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
