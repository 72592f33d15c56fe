"""omnid_train.results_table: the table python3 -m omnid_train.cells prints (docs/results.md), from rollout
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


def rollout(path, seeds, wins, subgoals=None):
    """A rollout JSON with per-episode records: episode seed s succeeded iff s is in wins."""
    path.parent.mkdir(parents=True, exist_ok=True)
    per = [{"seed": s, "success": s in wins, "subgoal": s in (subgoals or wins)} for s in seeds]
    k, n = sum(e["success"] for e in per), len(per)
    g = sum(e["subgoal"] for e in per)
    path.write_text(json.dumps({"successes": k, "episodes": n, "success_rate": k / n, "subgoals": g,
                                "success_rate_wilson95": list(results_table.wilson(k, n)),
                                "subgoal_rate_wilson95": list(results_table.wilson(g, n)),
                                "per_episode": per}))


def test_wilson_matches_omnid_sim():
    # docs/results/lift/nominal/lift_pc.json: omnid-sim's interval for 24 of 50.
    lo, hi = results_table.wilson(24, 50)
    assert abs(lo - 0.347971) < 1e-6 and abs(hi - 0.614883) < 1e-6
    assert results_table.wilson(0, 50)[0] < 1e-12
    assert results_table.wilson(0, 0) == (0.0, 1.0)


def test_folders_on_other_seeds_are_pooled_and_an_overlap_is_refused(tmp_path):
    a, b = tmp_path / "s100", tmp_path / "s200"
    rollout(a / "nominal" / "pc.json", range(100, 110), {100, 101, 102})
    rollout(b / "nominal" / "pc.json", range(200, 210), {200})
    rollout(a / "nominal" / "composed.json", range(100, 110), {100, 101, 102, 103, 104})
    cells = results_table.pool([str(a), str(b)])
    pc = cells[("nominal", "pc")]
    assert (pc["successes"], pc["episodes"], len(pc["per_episode"])) == (4, 20, 20)
    assert pc["success_rate_wilson95"] == list(results_table.wilson(4, 20))
    # A cell only one folder has is kept as it is.
    assert cells[("nominal", "composed")]["episodes"] == 10
    rollout(tmp_path / "again" / "nominal" / "pc.json", range(105, 115), set())
    try:
        results_table.pool([str(a), str(tmp_path / "again")])
    except ValueError as e:
        assert "repeats episode seed 105" in str(e) and "nominal/pc.json" in str(e)
    else:
        raise AssertionError("overlapping seeds were pooled")
    assert results_table.main([str(a), str(tmp_path / "again")]) == 1


def test_paired_compares_episode_by_episode_with_the_best_single(tmp_path, capsys):
    seeds = range(20)
    # The best single expert wins seeds 0-9; the composition wins 0-7 and 10-19 (10 won only by it,
    # 2 only by the expert): exact two-sided sign test over 12 discordant pairs.
    rollout(tmp_path / "nominal" / "rgb.json", seeds, set(range(10)))
    rollout(tmp_path / "nominal" / "pc.json", seeds, set(range(5)))
    rollout(tmp_path / "nominal" / "composed.json", seeds, set(range(8)) | set(range(10, 20)))
    w, l, p = results_table.mcnemar(json.loads((tmp_path / "nominal" / "composed.json").read_text()),
                                    json.loads((tmp_path / "nominal" / "rgb.json").read_text()))
    assert (w, l) == (10, 2)
    assert abs(p - 2 * (1 + 12 + 66) / 2 ** 12) < 1e-12
    assert results_table.main([str(tmp_path), "--paired"]) == 0
    out = capsys.readouterr().out
    assert "| +40.0 (10:2, p 0.039) |" in out
    # Without per-episode records there is nothing to pair: the gain alone.
    cell(tmp_path / "plain" / "nominal" / "pc.json", 5, 10)
    cell(tmp_path / "plain" / "nominal" / "composed.json", 6, 10)
    assert "| +10.0 |" in results_table.table(results_table.load(str(tmp_path / "plain")), paired=True)


def test_sampler_steps_rows_are_step_counts_in_order_and_other_variants_are_ignored(tmp_path, capsys):
    from omnid_train import sampler_steps

    cell(tmp_path / "ddim50" / "lift" / "nominal" / "lift_pc.json", 30, 50)
    cell(tmp_path / "ddim50" / "lift" / "nominal" / "composed.json", 44, 50)
    cell(tmp_path / "ddim10" / "lift" / "nominal" / "lift_pc.json", 25, 50)
    cell(tmp_path / "ddim10" / "lift" / "nominal" / "composed.json", 34, 50)
    cell(tmp_path / "ddim10" / "lift" / "lighting" / "lift_pc.json", 1, 50)  # another variant
    cell(tmp_path / "ddim20" / "stack" / "nominal" / "stack_pc.json", 2, 50)  # another task
    (tmp_path / "notes").mkdir()  # not a ddim<K> folder
    png = tmp_path / "steps.png"
    assert sampler_steps.main([str(tmp_path), "--png", str(png)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "| DDIM steps | lift_pc | composed |"
    # 10 before 50 (numeric order, not the folders' names), and no ddim20 row: it has no lift.
    assert lines[2] == "| 10 | 25/50 (50%) [40, 60] | 34/50 (68%) [58, 78] |"
    assert lines[3] == "| 50 | 30/50 (60%) [50, 70] | 44/50 (88%) [78, 98] |"
    assert len(lines) == 4 and png.stat().st_size > 1000
    assert sampler_steps.main([str(tmp_path), "--variant", "background"]) == 1


def test_composed_variants_are_combined_columns_not_single_experts(tmp_path):
    cell(tmp_path / "nominal" / "lift_pc.json", 20, 50)
    cell(tmp_path / "nominal" / "lift_rgb.json", 25, 50)
    cell(tmp_path / "nominal" / "composed.json", 30, 50)
    cell(tmp_path / "nominal" / "composed_w0.5.json", 40, 50)  # would be the "best single" if single
    cell(tmp_path / "nominal" / "gated.json", 35, 50)
    lines = results_table.table(results_table.load(str(tmp_path))).splitlines()
    assert lines[0] == ("| variant | lift_pc | lift_rgb | composed | composed_w0.5 | gated | composed - best single |"
                        " composed_w0.5 - best single | gated - best single |")
    assert lines[2].endswith("| +10 | +30 | +20 |")


def test_columns_keeps_only_the_named_columns(tmp_path, capsys):
    cell(tmp_path / "nominal" / "lift_pc.json", 25, 50)
    cell(tmp_path / "nominal" / "lift_rgb.json", 10, 50)
    cell(tmp_path / "nominal" / "composed.json", 31, 50)
    assert results_table.main([str(tmp_path), "--columns", "lift_rgb,composed"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "| variant | lift_rgb | composed | composed - best single |"
    assert results_table.main([str(tmp_path), "--columns", "nothing"]) == 1
