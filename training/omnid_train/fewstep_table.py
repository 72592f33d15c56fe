"""Few-step students against their 50-step parents, closed loop, as markdown (docs/results.md).

    python3 -m omnid_train.fewstep_table --family flow \
        --students docs/results/lift_fewstep docs/results/lift_fewstep/seed30000 ... \
        --teachers docs/results/lift_ddim50/seed20000 docs/results/lift_ddim50/seed30000 ...

Each folder holds <variant>/<cell>.json (omnid-sim rollout JSON); folders are seed sets and are
pooled by episode seed (a seed held twice for one cell is refused). Students are lift_pc_<f>,
lift_rgb_<f>, lift_<f> and lift_<f>_gated; their parents lift_pc, lift_rgb, composed and gated. Only
the seeds both sides ran are counted, so every comparison is paired; a row gives successes of
student and parent, the difference in points and the exact two-sided McNemar p on the episodes
only one of them won.

With --teacher-family F the other side is a second family of students instead (lift_rgb_dit_cm
against lift_rgb_cm: the transformer consistency student against the U-Net one, both from the
same encoder), read from the --teachers folders; a pair neither side ran is left out.
"""
import argparse
import json
import math
import os
import sys

VARIANTS = ["nominal", "background", "lighting", "camera_shift", "object_color"]
PAIRS = [("lift_pc_{f}", "lift_pc", "point cloud alone"), ("lift_rgb_{f}", "lift_rgb", "RGB alone"),
         ("lift_{f}", "composed", "composed 0.4 / 0.6"), ("lift_{f}_gated", "gated", "gated")]


def episodes(dirs, variant, cell):
    """{episode seed: success} pooled over dirs."""
    out = {}
    for d in dirs:
        path = os.path.join(d, variant, cell + ".json")
        if not os.path.exists(path):
            continue
        with open(path) as f:
            r = json.load(f)
        for ep in r["per_episode"]:
            if ep["seed"] in out:
                raise ValueError(f"{path}: episode seed {ep['seed']} is in two folders")
            out[ep["seed"]] = bool(ep["success"])
    return out


def mcnemar(w: int, l: int) -> float:
    n = w + l
    if n == 0:
        return 1.0
    k = min(w, l)
    p = sum(math.comb(n, i) for i in range(k + 1)) / 2 ** n
    return min(1.0, 2 * p)


def cell(k, n):
    return f"{k}/{n} ({100 * k / n:.1f} %)" if n else "-"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--family", required=True, help="the students' suffix: cm or flow")
    ap.add_argument("--students", nargs="+", required=True)
    ap.add_argument("--teachers", nargs="+", required=True)
    ap.add_argument("--teacher-family", help="compare with these students (e.g. cm) instead of the 50-step parents")
    ap.add_argument("--png", help="also draw student and parent per variant as grouped bars")
    a = ap.parse_args(argv)
    other = (lambda s, t: s.format(f=a.teacher_family)) if a.teacher_family else (lambda s, t: t)  # noqa: E731
    legend = other if a.teacher_family else (lambda s, t: f"{t} (50 DDIM)")  # noqa: E731
    pairs = [(s, t, label) for s, t, label in PAIRS
             if any(episodes(a.students, v, s.format(f=a.family)) and episodes(a.teachers, v, other(s, t))
                    for v in VARIANTS)]
    bars = {}  # (variant, pair label) -> (student rate, parent rate, n)
    print("| variant | " + " | ".join(f"{label}: {s.format(f=a.family)} vs {other(s, t)} (points, McNemar p)"
                                      for s, t, label in pairs) + " |")
    print("|---" * (len(pairs) + 1) + "|")
    totals = {t: [0, 0, 0, 0, 0] for _, t, _ in pairs}  # student wins, teacher wins, n, only s, only t
    for v in VARIANTS:
        row = [v]
        for s, t, _ in pairs:
            se, te = episodes(a.students, v, s.format(f=a.family)), episodes(a.teachers, v, other(s, t))
            seeds = sorted(set(se) & set(te))
            ks, kt = sum(se[x] for x in seeds), sum(te[x] for x in seeds)
            w = sum(se[x] and not te[x] for x in seeds)
            l = sum(te[x] and not se[x] for x in seeds)
            n = len(seeds)
            for i, val in enumerate((ks, kt, n, w, l)):
                totals[t][i] += val
            if n:
                bars[(v, t)] = (ks / n, kt / n, n)
            row.append(f"{cell(ks, n)} vs {cell(kt, n)}: {100 * (ks - kt) / n:+.1f} (p {mcnemar(w, l):.2g})"
                       if n else "-")
        print("| " + " | ".join(row) + " |")
    row = ["**pooled**"]
    for _, t, _ in pairs:
        ks, kt, n, w, l = totals[t]
        row.append(f"{cell(ks, n)} vs {cell(kt, n)}: {100 * (ks - kt) / n:+.1f} (p {mcnemar(w, l):.2g})"
                   if n else "-")
    print("| " + " | ".join(row) + " |")
    if a.png:
        draw(a.png, a.family, bars, pairs, legend)
    return 0


def draw(path, family, bars, pairs, legend):
    """Grouped bars per pair: legend(student pattern, parent) names the grey bars."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(pairs), figsize=(4 * len(pairs), 3.6), sharey=True, squeeze=False)
    axes = axes[0]
    for ax, (s, t, label) in zip(axes, pairs):
        xs = range(len(VARIANTS))
        stu = [100 * bars.get((v, t), (0, 0, 0))[0] for v in VARIANTS]
        par = [100 * bars.get((v, t), (0, 0, 0))[1] for v in VARIANTS]
        ax.bar([x - 0.2 for x in xs], par, 0.4, label=legend(s, t), color="#999999")
        ax.bar([x + 0.2 for x in xs], stu, 0.4, label=s.format(f=family), color="#1f77b4")
        ax.set_xticks(list(xs))
        ax.set_xticklabels(VARIANTS, rotation=30, ha="right", fontsize=8)
        n = max((b[2] for (v, tt), b in bars.items() if tt == t), default=0)
        ax.set_title(f"{label} ({n} episodes a bar)", fontsize=9)
        ax.legend(fontsize=7, loc="lower left")
        ax.set_ylim(0, 100)
    axes[0].set_ylabel("closed-loop success, %")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    sys.exit(main())
