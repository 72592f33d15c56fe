"""Success and probe distance against training windows, from a run's exports along the way.

    python3 -m omnid_train.curve --run runs/train/lift_bev_long --data runs/data/lift.hdf5 \\
        --task lift --name lift_bev --windows-before 140064 \\
        --prior "4377 steps=140064:docs/results/lift_bev/seed20000/nominal/lift_bev.json:docs/results/probe/lift_bev.json" \\
        --out docs/results/lift_bev_curve

For every `at_<step>/` export of the run (omnid_train --export-every) and the run's final export:
the localization probe (omnid_train.probe, 40 demos) and closed-loop cells (omnid_train.cells, one
server for all; --variants, default nominal; 50 episodes on the seeds of docs/results.md), the
expert served alone as `--name` at `--sampler` (default DDIM 50). Windows seen = --windows-before
+ step x the run's batch size. --prior adds points measured earlier (LABEL=WINDOWS:CELL_JSON:PROBE_JSON; {variant} in CELL_JSON
stands for each variant).
Writes OUT/curve.json and OUT/curve.png; resumable (a probe or cell whose JSON exists is kept).
"""
import argparse
import json
import os
import pathlib
import re
import sys
import tempfile

import yaml

from . import cells, probe


def exports(run: pathlib.Path):
    """(step, folder) of each export along the way, then the final one, by step."""
    out = []
    for d in run.iterdir():
        m = re.fullmatch(r"at_(\d+)", d.name)
        if m and (d / "expert.yaml").exists():
            out.append((int(m.group(1)), d))
    if (run / "expert.yaml").exists():
        steps = (yaml.safe_load((run / "expert.yaml").read_text()).get("training") or {}).get("steps")
        if steps is not None:
            out.append((int(steps), run))
    return sorted(out)


def probe_stats(path: pathlib.Path, objects) -> dict:
    """The probe's figures for the first of `objects` (default: the first object it measured)."""
    chunk = json.loads(path.read_text())["expert_chunk"]
    return chunk[objects.split(",")[0]] if objects else next(iter(chunk.values()))


def batch_size(folder: pathlib.Path) -> int:
    return int(yaml.safe_load((folder / "expert.yaml").read_text())["training"]["batch_size"])


def plot(points, variants, png, title, reference=None):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 4))
    xs = [p["windows"] / 1e3 for p in points]
    for i, v in enumerate(variants):
        ax.plot(xs, [p["cells"].get(v, {}).get("successes", float("nan")) for p in points], "o-", color=f"C{i}",
                label=f"{v} (of 50)")
        if reference and v in reference["cells"]:
            ax.axhline(reference["cells"][v], color=f"C{i}", ls=":", lw=1)
    if reference:
        ax.plot([], [], "k:", lw=1, label=f"{reference['name']} (dotted, same colours)")
    ax.set_xlabel("training windows seen (thousands)")
    ax.set_ylabel("successes")
    ax2 = ax.twinx()
    ax2.plot(xs, [p["probe_median_cm"] for p in points], "s--", color="grey", label="probe median (cm)")
    ax2.set_ylabel("probe: median distance to the object (cm)")
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, loc="center right", fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(png, dpi=110)


def sampler_yaml(spec: str) -> str:
    """The policy's sampler line for omnid-sim's KIND[:STEPS][:euler|heun] (the family's sampler, so
    that the server accepts the policy: a flow expert refuses the default DDIM)."""
    parts = spec.split(":")
    fields = [f"kind: {parts[0]}"]
    if len(parts) > 1 and parts[1]:
        fields.append(f"steps: {int(parts[1])}")
    if len(parts) > 2 and parts[2]:
        fields.append(f"method: {parts[2]}")
    return "sampler: {" + ", ".join(fields) + "}\n"


def main(argv=None):
    ap = argparse.ArgumentParser(prog="omnid_train.curve", description=__doc__.splitlines()[0])
    ap.add_argument("--run", required=True, help="an omnid_train output folder with at_<step>/ exports")
    ap.add_argument("--data", required=True, help="the demos the probe reads")
    ap.add_argument("--task", default="lift")
    ap.add_argument("--robot", default="gripper", help="omnid-sim's robot (gripper | arm)")
    ap.add_argument("--name", required=True, help="the expert's name in the policy (e.g. lift_bev)")
    ap.add_argument("--windows-before", type=int, default=0, help="windows the run's init expert had seen")
    ap.add_argument("--prior", action="append", default=[],
                    help="LABEL=WINDOWS:CELL_JSON:PROBE_JSON ({variant} in CELL_JSON: each variant's)")
    ap.add_argument("--variants", default="nominal")
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--seed", type=int, default=20000)
    ap.add_argument("--sampler", default="ddim:50")
    ap.add_argument("--steps", default=None, help="only these export steps (comma-separated)")
    ap.add_argument("--objects", default=None, help="the probe's objects (default: the task's)")
    ap.add_argument("--reference", default=None,
                    help="NAME=CELL_JSON ({variant} for each variant's): drawn as dotted lines, e.g. lift_rgb")
    ap.add_argument("--out", required=True)
    a = ap.parse_args(argv)
    run, out = pathlib.Path(a.run).resolve(), pathlib.Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    variants = a.variants.split(",")
    todo = exports(run)
    if a.steps:
        keep = {int(s) for s in a.steps.split(",")}
        todo = [(s, d) for s, d in todo if s in keep]
    if not todo:
        raise SystemExit(f"curve: {run} has no exports (train with --export-every N)")
    points = []
    for label_spec in a.prior:
        label, _, rest = label_spec.partition("=")
        windows, cell, probe_json = rest.split(":")
        cs = {}
        for v in variants:  # CELL_JSON may name the variant as {variant}
            f = pathlib.Path(cell.replace("{variant}", v))
            if f.exists() and ("{variant}" in cell or v == variants[0]):
                c = json.loads(f.read_text())
                cs[v] = {"successes": c["successes"], "episodes": c["episodes"]}
        pr = probe_stats(pathlib.Path(probe_json), a.objects)
        points.append({"label": label, "windows": int(windows), "prior": True, "cells": cs,
                       "probe_median_cm": pr["median_cm"], "probe_within_2cm": pr["within"]})
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = pathlib.Path(tmp_name)
        policies, models, columns = [], [], []
        for step, d in todo:
            tag = f"{a.name}_at_{step}"
            link = tmp / tag
            os.symlink(d, link)
            models.append(link)
            pol = tmp / f"curve_{tag}.yaml"
            pol.write_text(f"name: curve_{tag}\nexperts: [{{name: {a.name}, model: {tag}}}]\n"
                           + sampler_yaml(a.sampler))
            policies.append(pol)
            columns.append(f"{tag}=curve_{tag}")
            pj = out / f"probe_{tag}.json"
            if not pj.exists():
                # Relative paths: the JSON records them, and it is committed.
                probe.main(["--expert", os.path.relpath(d), "--data", os.path.relpath(a.data), "--demos", "40", "--json", str(pj)]
                           + (["--objects", a.objects] if a.objects else []))
        args = ["custom", "--task", a.task, "--robot", a.robot, "--variants", a.variants, "--episodes", str(a.episodes), "--seed",
                str(a.seed), "--sampler", a.sampler, "--out", str(out / "cells"), "--no-table"]
        for m in models:
            args += ["--model", str(m)]
        for p in policies:
            args += ["--policy-file", str(p)]
        for c in columns:
            args += ["--column", c]
        cells.main(args)
    for step, d in todo:
        tag = f"{a.name}_at_{step}"
        pr = probe_stats(out / f"probe_{tag}.json", a.objects)
        cs = {}
        for v in variants:
            c = json.loads((out / "cells" / v / f"{tag}.json").read_text())
            cs[v] = {"successes": c["successes"], "episodes": c["episodes"]}
        points.append({"label": f"+{step} steps", "step": step, "windows": a.windows_before + step * batch_size(d),
                       "cells": cs, "probe_median_cm": pr["median_cm"], "probe_within_2cm": pr["within"]})
    points.sort(key=lambda p: p["windows"])
    (out / "curve.json").write_text(json.dumps({"run": run.name, "expert": a.name, "sampler": a.sampler,
                                                "seed": a.seed, "points": points}, indent=1))
    reference = None
    if a.reference:
        rname, _, rcell = a.reference.partition("=")
        reference = {"name": rname, "cells": {}}
        for v in variants:
            f = pathlib.Path(rcell.replace("{variant}", v))
            if f.exists():
                reference["cells"][v] = json.loads(f.read_text())["successes"]
    plot(points, variants, out / "curve.png", f"{a.name}: success and probe against windows seen", reference)
    if a.reference:
        print(f"reference {reference['name']}: " + ", ".join(f"{v} {n}/50" for v, n in reference["cells"].items()))
    print(f"{'point':>16s} {'windows':>9s} " + " ".join(f"{v:>14s}" for v in variants) + "  probe (cm)")
    for p in points:
        print(f"{p['label']:>16s} {p['windows']:9d} "
              + " ".join(f"{p['cells'].get(v, {}).get('successes', '-')!s:>11s}/50" for v in variants)
              + f"  {p['probe_median_cm']:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
