"""omnid_train.results_table: the table scripts/results.sh prints (docs/results.md), from rollout
JSON files laid out as <dir>/<variant>/<column>.json."""
from __future__ import annotations

import json
import sys

from omnid_testing import REPO

sys.path.insert(0, str(REPO / "training"))

from omnid_train import results_table  # noqa: E402


def cell(path, successes, episodes):
    path.parent.mkdir(parents=True, exist_ok=True)
    rate = successes / episodes
    path.write_text(json.dumps({"successes": successes, "episodes": episodes, "success_rate": rate,
                                "success_rate_wilson95": [max(0.0, rate - 0.1), min(1.0, rate + 0.1)]}))


def test_rows_columns_and_the_gain_over_the_best_single_expert(tmp_path):
    cell(tmp_path / "nominal" / "lift_pc.json", 25, 50)
    cell(tmp_path / "nominal" / "lift_rgb.json", 10, 50)
    cell(tmp_path / "nominal" / "composed.json", 31, 50)
    cell(tmp_path / "camera_shift" / "lift_pc.json", 20, 50)
    cell(tmp_path / "camera_shift" / "lift_rgb.json", 30, 50)
    cell(tmp_path / "camera_shift" / "composed.json", 26, 50)
    cell(tmp_path / "camera_shift" / "gated.json", 40, 50)
    text = results_table.table(results_table.load(str(tmp_path)))
    lines = text.splitlines()
    # Singles first (sorted), then composed and gated, then one gain column per combined policy.
    assert lines[0] == ("| variant | lift_pc | lift_rgb | composed | gated | composed - best single |"
                        " gated - best single |")
    # Variants in the simulator's order: nominal before camera_shift.
    assert lines[2].startswith("| nominal | 25/50 (50%) [40, 60] | 10/50 (20%) [10, 30] | 31/50 (62%)")
    assert lines[2].endswith("| +12 |  |")
    assert lines[3].startswith("| camera_shift |")
    assert lines[3].endswith("| -8 | +20 |")


def test_main_draws_the_bars_and_refuses_an_empty_folder(tmp_path, capsys):
    cell(tmp_path / "r" / "nominal" / "a.json", 1, 2)
    # omnid-sim's Wilson bound for 0 successes can come out a hair above 0 (6.9e-18).
    (tmp_path / "r" / "nominal" / "b.json").write_text(json.dumps(
        {"successes": 0, "episodes": 50, "success_rate": 0.0, "success_rate_wilson95": [6.938893903907228e-18, 0.0713]}))
    png = tmp_path / "t.png"
    assert results_table.main([str(tmp_path / "r"), "--png", str(png)]) == 0
    assert png.stat().st_size > 1000
    assert "| nominal | 1/2 (50%)" in capsys.readouterr().out
    (tmp_path / "empty").mkdir()
    assert results_table.main([str(tmp_path / "empty")]) == 1


def test_subgoal_counts_the_first_stage_and_leaves_older_cells_empty(tmp_path):
    cell(tmp_path / "nominal" / "stack_pc.json", 0, 10)
    r = json.loads((tmp_path / "nominal" / "stack_pc.json").read_text())
    r.update(subgoal="pick", subgoals=4, subgoal_rate_wilson95=[0.17, 0.69])
    (tmp_path / "nominal" / "stack_pc.json").write_text(json.dumps(r))
    cell(tmp_path / "nominal" / "stack_rgb.json", 1, 10)  # written before omnid-sim had subgoals
    cell(tmp_path / "nominal" / "composed.json", 1, 10)
    cells = results_table.load(str(tmp_path))
    success = results_table.table(cells).splitlines()[2]
    assert success == ("| nominal | 0/10 (0%) [0, 10] | 1/10 (10%) [0, 20] | 1/10 (10%) [0, 20] | +0 |")
    pick = results_table.table(cells, subgoal=True).splitlines()[2]
    assert pick == "| nominal | 4/10 (40%) [17, 69] |  |  |  |"
