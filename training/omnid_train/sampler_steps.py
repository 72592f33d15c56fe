"""Success against the number of sampler steps, from python3 -m omnid_train.cells sampler-steps.

    python3 -m omnid_train.sampler_steps runs/sampler_steps [--task lift] [--variant nominal]
        [--png steps.png]

Reads <dir>/ddim<K>/<task>/<variant>/<column>.json (omnid-sim rollout JSON written by
python3 -m omnid_train.cells sampler-steps) and prints one row per step count, one
column per policy (successes/episodes, rate, Wilson 95%); --png draws one curve per policy.
"""

import argparse
import os
import re
import sys

from omnid_train.results_table import cell_text, load, metric, order


def collect(directory, task, variant):
    """{steps: {column: rollout JSON}} for every ddim<K> folder that has the task and variant."""
    out = {}
    for name in os.listdir(directory):
        m = re.fullmatch(r"ddim(\d+)", name)
        path = os.path.join(directory, name, task)
        if not m or not os.path.isdir(path):
            continue
        cells = {c: r for (v, c), r in load(path).items() if v == variant}
        if cells:
            out[int(m.group(1))] = cells
    return dict(sorted(out.items()))


def columns_of(by_steps):
    cells = {("x", c): r for row in by_steps.values() for c, r in row.items()}
    return order(cells)[1]


def table(by_steps):
    columns = columns_of(by_steps)
    lines = ["| DDIM steps | " + " | ".join(columns) + " |", "|" + "---|" * (len(columns) + 1)]
    for k, row in by_steps.items():
        lines.append("| %d | " % k + " | ".join(cell_text(metric(row[c])) if c in row else ""
                                              for c in columns) + " |")
    return "\n".join(lines)


def plot(by_steps, path, title):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    for c in columns_of(by_steps):
        pts = [(k, metric(row[c])) for k, row in by_steps.items() if c in row]
        xs = [k for k, _ in pts]
        ys = [m[2] for _, m in pts]
        err = [[max(0.0, m[2] - m[3]) for _, m in pts], [max(0.0, m[4] - m[2]) for _, m in pts]]
        ax.errorbar(xs, ys, yerr=err, marker="o", capsize=3, label=c)
    ax.set_xscale("log")
    ax.set_xticks(list(by_steps))
    ax.set_xticklabels([str(k) for k in by_steps])
    ax.set_xlabel("DDIM steps")
    ax.set_ylabel("success (Wilson 95%)")
    ax.set_ylim(0, 1)
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dir")
    ap.add_argument("--task", default="lift")
    ap.add_argument("--variant", default="nominal")
    ap.add_argument("--png")
    args = ap.parse_args(argv)
    by_steps = collect(args.dir, args.task, args.variant) if os.path.isdir(args.dir) else {}
    if not by_steps:
        print("sampler_steps: no ddim<K>/%s/%s cells in %s" % (args.task, args.variant, args.dir),
              file=sys.stderr)
        return 1
    print(table(by_steps))
    if args.png:
        plot(by_steps, args.png, "%s, %s: success against DDIM steps" % (args.task, args.variant))
    return 0


if __name__ == "__main__":
    sys.exit(main())
