"""omnid_train.fewstep_table: few-step students against their 50-step parents, or against another
family of students (--teacher-family), paired by episode seed."""
from __future__ import annotations

import json
import sys

from omnid_testing import REPO

sys.path.insert(0, str(REPO / "training"))

from omnid_train import fewstep_table  # noqa: E402


def cell(path, wins, seed0=20000):
    """A rollout JSON whose episode seed0 + i succeeded iff wins[i]."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"per_episode": [{"seed": seed0 + i, "success": bool(w)}
                                                for i, w in enumerate(wins)]}))


def test_students_against_parents_and_against_another_family(tmp_path, capsys):
    s, t = tmp_path / "students", tmp_path / "teachers"
    # nominal: the transformer student wins episodes 0-7, the U-Net student 0-1, the parent 0-3.
    cell(s / "nominal" / "lift_rgb_dit_cm.json", [1] * 8 + [0] * 2)
    cell(s / "nominal" / "lift_rgb_cm.json", [1] * 2 + [0] * 8)
    cell(t / "nominal" / "lift_rgb.json", [1] * 4 + [0] * 6)
    # background: the parent ran 5 of the student's 10 seeds; only those 5 count.
    cell(s / "background" / "lift_rgb_dit_cm.json", [1] * 10)
    cell(t / "background" / "lift_rgb.json", [0] * 5)

    assert fewstep_table.main(["--family", "dit_cm", "--students", str(s), "--teachers", str(t)]) == 0
    lines = capsys.readouterr().out.splitlines()
    # Only the pair that both sides ran: no point-cloud, composed or gated column.
    assert lines[0] == "| variant | RGB alone: lift_rgb_dit_cm vs lift_rgb (points, McNemar p) |"
    # 8 vs 4 of 10: the student alone won 4 episodes, the parent none; p = 2 / 2^4.
    assert lines[2] == "| nominal | 8/10 (80.0 %) vs 4/10 (40.0 %): +40.0 (p 0.12) |"
    assert lines[3] == "| background | 5/5 (100.0 %) vs 0/5 (0.0 %): +100.0 (p 0.062) |"
    assert lines[-1].startswith("| **pooled** | 13/15 (86.7 %) vs 4/15 (26.7 %): +60.0")

    assert fewstep_table.main(["--family", "dit_cm", "--teacher-family", "cm", "--students", str(s),
                               "--teachers", str(s), "--png", str(tmp_path / "bars.png")]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "| variant | RGB alone: lift_rgb_dit_cm vs lift_rgb_cm (points, McNemar p) |"
    assert lines[2] == "| nominal | 8/10 (80.0 %) vs 2/10 (20.0 %): +60.0 (p 0.031) |"
    assert lines[3] == "| background | - |"
    assert (tmp_path / "bars.png").stat().st_size > 0
