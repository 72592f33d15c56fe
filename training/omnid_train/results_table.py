"""The results table of scripts/results.sh as markdown: one row per variant, one column per policy.

    python3 -m omnid_train.results_table runs/results/lift [--png table.png] [--subgoal]

Reads <dir>/<variant>/<column>.json (omnid-sim rollout JSON). Each cell is successes/episodes, the
rate in percent and its Wilson 95% interval. The last two columns compare the composed (and gated)
policy with the best single expert of the same row, in percentage points. With --subgoal the
cells count the episodes that reached the task's first stage instead (omnid-sim's "subgoal":
lift "grasp", stack "pick"); cells recorded before omnid-sim reported it stay empty.
"""

import argparse
import json
import os
import sys

VARIANTS = ["nominal", "background", "lighting", "camera_shift", "distractors", "object_color",
            "depth_noise"]
COMBINED = ["composed", "gated"]


def load(directory):
    cells = {}
    for variant in sorted(os.listdir(directory)):
        vdir = os.path.join(directory, variant)
        if not os.path.isdir(vdir):
            continue
        for name in sorted(os.listdir(vdir)):
            if name.endswith(".json"):
                with open(os.path.join(vdir, name)) as f:
                    cells[(variant, name[:-5])] = json.load(f)
    return cells


def order(cells):
    variants = [v for v in VARIANTS if any(k[0] == v for k in cells)]
    variants += sorted({k[0] for k in cells} - set(variants))
    columns = sorted({k[1] for k in cells} - set(COMBINED))
    columns += [c for c in COMBINED if any(k[1] == c for k in cells)]
    return variants, columns


def metric(r, subgoal=False):
    """(count, episodes, rate, wilson low, wilson high) of success or of the subgoal; None when the
    cell does not have it."""
    if r is None:
        return None
    key, interval = ("subgoals", "subgoal_rate_wilson95") if subgoal else ("successes", "success_rate_wilson95")
    if key not in r:
        return None
    n = r["episodes"]
    lo, hi = r[interval]
    return r[key], n, (r[key] / n if n else 0.0), lo, hi


def cell_text(m):
    k, n, rate, lo, hi = m
    return "%d/%d (%.0f%%) [%.0f, %.0f]" % (k, n, 100 * rate, 100 * lo, 100 * hi)


def table(cells, subgoal=False):
    variants, columns = order(cells)
    singles = [c for c in columns if c not in COMBINED]
    combined = [c for c in columns if c in COMBINED]
    head = ["variant"] + columns + ["%s - best single" % c for c in combined]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for v in variants:
        row = [v]
        m = {c: metric(cells.get((v, c)), subgoal) for c in columns}
        for c in columns:
            row.append(cell_text(m[c]) if m[c] else "")
        best = max((m[c][2] for c in singles if m[c]), default=None)
        for c in combined:
            row.append("%+.0f" % (100 * (m[c][2] - best)) if m[c] and best is not None else "")
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def plot(cells, path, subgoal=False):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    variants, columns = order(cells)
    fig, ax = plt.subplots(figsize=(1.6 * len(variants) + 2, 3.6))
    width = 0.8 / max(1, len(columns))
    for i, c in enumerate(columns):
        xs, ys, lo, hi = [], [], [], []
        for k, v in enumerate(variants):
            m = metric(cells.get((v, c)), subgoal)
            if not m:
                continue
            _, _, rate, a, b = m
            xs.append(k + (i - (len(columns) - 1) / 2) * width)
            ys.append(rate)
            lo.append(max(0.0, rate - a))  # the interval's rounding can put a bound past the rate
            hi.append(max(0.0, b - rate))
        ax.bar(xs, ys, width, yerr=[lo, hi], capsize=2, label=c)
    ax.set_xticks(range(len(variants)))
    ax.set_xticklabels(variants, rotation=20)
    name = next((r.get("subgoal") for r in cells.values() if r.get("subgoal")), "subgoal")
    ax.set_ylabel("%s (Wilson 95%%)" % (name if subgoal else "success"))
    ax.set_ylim(0, 1)
    ax.legend(fontsize=8, ncol=len(columns))
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dir")
    ap.add_argument("--png", help="also draw the table as grouped bars")
    ap.add_argument("--subgoal", action="store_true",
                    help="count episodes that reached the task's first stage (lift grasp, stack pick)")
    args = ap.parse_args(argv)
    cells = load(args.dir)
    if not cells:
        print("no results in %s" % args.dir, file=sys.stderr)
        return 1
    print(table(cells, args.subgoal))
    if args.png:
        plot(cells, args.png, args.subgoal)
    return 0


if __name__ == "__main__":
    sys.exit(main())
