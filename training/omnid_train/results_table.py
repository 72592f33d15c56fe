"""The results table of python3 -m omnid_train.cells as markdown: one row per variant, one column per policy.

    python3 -m omnid_train.results_table runs/results/lift [--png table.png] [--subgoal]
    python3 -m omnid_train.results_table DIR_SEEDS_A DIR_SEEDS_B ... [--paired]

Reads <dir>/<variant>/<column>.json (omnid-sim rollout JSON). Each cell is successes/episodes, the
rate in percent and its Wilson 95% interval. The last two columns compare the composed (and gated)
policy with the best single expert of the same row, in percentage points; a column named
composed_<x> or gated_<x> (the same policy with other weights, say) counts as combined too. With --subgoal the
cells count the episodes that reached the task's first stage instead (omnid-sim's "subgoal":
lift "grasp", stack "pick"); cells recorded before omnid-sim reported it stay empty.

Several folders (the same policies on other episode seeds) are pooled: a cell sums its episodes
over the folders that have it, and its Wilson interval is recomputed; an episode seed that two
folders both hold for the same cell is refused. With --paired every combined policy is also
compared with the best single expert of its row episode by episode (the columns of a row ran on
the same seeds): "+d (w:l, p)" is the gain in points, the episodes only the combined policy won and
only the expert won, and the exact two-sided McNemar (sign) test's p-value on those discordant
pairs.
"""

import argparse
import json
import math
import os
import sys

VARIANTS = ["nominal", "background", "lighting", "camera_shift", "distractors", "object_color",
            "depth_noise"]
COMBINED = ["composed", "gated"]


def is_combined(column):
    """composed, gated, and their variants named <kind>_<anything> (composed_w0.5: other weights)."""
    return any(column == c or column.startswith(c + "_") for c in COMBINED)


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


def wilson(k, n, z=1.959963984540054):
    """The Wilson score interval of k successes in n trials (omnid-sim's, docs/sim.md)."""
    if n == 0:
        return 0.0, 1.0
    p = k / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return max(0.0, mid - half), min(1.0, mid + half)


def pool(folders):
    """The cells of several result folders, summed per (variant, column); see the module doc."""
    pooled = {}
    for folder in folders:
        for key, r in load(folder).items():
            if key not in pooled:
                pooled[key] = dict(r, per_episode=list(r.get("per_episode", [])), folders=[folder])
                continue
            p = pooled[key]
            seen = {e["seed"] for e in p["per_episode"]}
            for e in r.get("per_episode", []):
                if e["seed"] in seen:
                    raise ValueError("%s/%s/%s.json repeats episode seed %d of an earlier folder (%s)"
                                     % (folder, key[0], key[1], e["seed"], ", ".join(p["folders"])))
            p["per_episode"] += r.get("per_episode", [])
            p["folders"].append(folder)
            p["episodes"] += r["episodes"]
            p["successes"] += r["successes"]
            if "subgoals" in p and "subgoals" in r:
                p["subgoals"] += r["subgoals"]
            else:
                p.pop("subgoals", None)
    for p in pooled.values():
        if len(p["folders"]) > 1:
            p["success_rate_wilson95"] = list(wilson(p["successes"], p["episodes"]))
            if "subgoals" in p:
                p["subgoal_rate_wilson95"] = list(wilson(p["subgoals"], p["episodes"]))
    return pooled


def mcnemar(a, b, subgoal=False):
    """(episodes only a won, episodes only b won, exact two-sided p) over the episode seeds both
    rollouts ran; None when either has no per-episode record."""
    key = "subgoal" if subgoal else "success"
    ea = {e["seed"]: bool(e.get(key)) for e in a.get("per_episode", [])}
    eb = {e["seed"]: bool(e.get(key)) for e in b.get("per_episode", [])}
    common = ea.keys() & eb.keys()
    if not common:
        return None
    wins = sum(1 for s in common if ea[s] and not eb[s])
    losses = sum(1 for s in common if eb[s] and not ea[s])
    n = wins + losses
    tail = sum(math.comb(n, k) for k in range(min(wins, losses) + 1)) / 2 ** n if n else 1.0
    return wins, losses, min(1.0, 2 * tail)


def order(cells):
    variants = [v for v in VARIANTS if any(k[0] == v for k in cells)]
    variants += sorted({k[0] for k in cells} - set(variants))
    names = {k[1] for k in cells}
    columns = sorted(c for c in names if not is_combined(c))
    for kind in COMBINED:  # composed first, then its variants, then gated and its variants
        columns += [kind] if kind in names else []
        columns += sorted(c for c in names if c.startswith(kind + "_"))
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


def table(cells, subgoal=False, paired=False):
    variants, columns = order(cells)
    singles = [c for c in columns if not is_combined(c)]
    combined = [c for c in columns if is_combined(c)]
    head = ["variant"] + columns + ["%s - best single" % c for c in combined]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for v in variants:
        row = [v]
        m = {c: metric(cells.get((v, c)), subgoal) for c in columns}
        for c in columns:
            row.append(cell_text(m[c]) if m[c] else "")
        best = max((m[c][2] for c in singles if m[c]), default=None)
        best_name = next((c for c in singles if m[c] and m[c][2] == best), None)
        for c in combined:
            if not m[c] or best is None:
                row.append("")
                continue
            text = "%+.1f" % (100 * (m[c][2] - best)) if paired else "%+.0f" % (100 * (m[c][2] - best))
            test = mcnemar(cells[(v, c)], cells[(v, best_name)], subgoal) if paired else None
            if test:
                text += " (%d:%d, p %.2g)" % test
            row.append(text)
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
    ap.add_argument("dir", nargs="+", help="a results folder; several are pooled (other seeds)")
    ap.add_argument("--png", help="also draw the table as grouped bars")
    ap.add_argument("--subgoal", action="store_true",
                    help="count episodes that reached the task's first stage (lift grasp, stack pick)")
    ap.add_argument("--paired", action="store_true",
                    help="test each combined policy against the row's best expert, episode by episode")
    ap.add_argument("--columns", help="only these columns (comma-separated), e.g. lift_rgb_dit_cm,lift_dit_edm")
    args = ap.parse_args(argv)
    try:
        cells = pool(args.dir) if len(args.dir) > 1 else load(args.dir[0])
    except ValueError as e:
        print("results_table: %s" % e, file=sys.stderr)
        return 1
    if args.columns:
        keep = set(args.columns.split(","))
        cells = {k: v for k, v in cells.items() if k[1] in keep}
    if not cells:
        print("no results in %s" % ", ".join(args.dir), file=sys.stderr)
        return 1
    print(table(cells, args.subgoal, args.paired))
    if args.png:
        plot(cells, args.png, args.subgoal)
    return 0


if __name__ == "__main__":
    sys.exit(main())
