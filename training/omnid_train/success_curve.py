"""Closed-loop success against training steps, from omnid_train.cells JSONs along a run.

    python3 -m omnid_train.success_curve --name stack_mask_mixed_drop \\
        --point 3000=docs/results/stack_mask_mixed/seed20000/{variant}/mixed_drop.json \\
        --point 9000=docs/results/stack_mask_mixed/drop_9000/{variant}/mixed_drop_9000.json \\
        --variants nominal,background,object_color --line "stack_mask_pad, nominal=36" \\
        --out docs/results/stack_mask_mixed/drop_curve.png

Each --point is STEP=PATH with {variant} standing for each variant; a variant whose JSON is
missing at a step is left out there. --line draws a horizontal reference (LABEL=SUCCESSES).
Prints the table it draws.
"""
import argparse
import json
import os


def read(path: str):
    if not os.path.exists(path):
        return None
    r = json.load(open(path))
    return r["successes"], r["episodes"]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--name", required=True)
    ap.add_argument("--point", action="append", required=True, help="STEP=PATH ({variant} in PATH)")
    ap.add_argument("--variants", default="nominal")
    ap.add_argument("--line", action="append", default=[], help="LABEL=SUCCESSES, a reference")
    ap.add_argument("--out", required=True, help="the PNG")
    a = ap.parse_args(argv)
    variants = a.variants.split(",")
    points = sorted((int(p.split("=", 1)[0]), p.split("=", 1)[1]) for p in a.point)
    rows = {v: [(s, read(path.format(variant=v))) for s, path in points] for v in variants}
    print("| step | " + " | ".join(variants) + " |")
    print("|---" * (len(variants) + 1) + "|")
    for i, (step, _) in enumerate(points):
        cells = [f"{rows[v][i][1][0]}/{rows[v][i][1][1]}" if rows[v][i][1] else "-" for v in variants]
        print(f"| {step} | " + " | ".join(cells) + " |")
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=110)
    episodes = 50
    for v in variants:
        pts = [(s, r[0], r[1]) for s, r in rows[v] if r]
        if pts:
            episodes = pts[0][2]
            ax.plot([p[0] for p in pts], [p[1] for p in pts], marker="o", label=v)
    for line in a.line:
        label, value = line.rsplit("=", 1)
        ax.axhline(float(value), linestyle="--", color="grey", linewidth=1)
        ax.text(points[0][0], float(value) + 0.4, label, color="grey", fontsize=8)
    ax.set_xlabel("training steps")
    ax.set_ylabel(f"successes of {episodes}")
    ax.set_ylim(0, episodes)
    ax.set_title(f"{a.name}: closed-loop success along training")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)
    fig.savefig(a.out)
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
