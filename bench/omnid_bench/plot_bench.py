"""plot_bench.py RESULT.json OUT.png: omnid-bench's throughput and p99 latency against robots."""
import json
import sys

import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

LABELS = {"omnid": "omnid (step batching)", "nobatch": "omnid --no-batching", "torch": "PyTorch eager gRPC"}


def main():
    data = json.load(open(sys.argv[1]))
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    styles = {"raw": "-", "png": "--"}
    for system in data["systems"]:
        for enc in data["encodings"]:
            rows = sorted((r for r in data["results"] if r["system"] == system and r["encoding"] == enc),
                          key=lambda r: r["robots"])
            if not rows:
                continue
            xs = [r["robots"] for r in rows]
            label = "%s, %s" % (LABELS.get(system, system), enc)
            ax1.plot(xs, [r["chunks_per_s"] or float("nan") for r in rows], styles.get(enc, "-"), marker="o", label=label)
            ax2.plot(xs, [r["latency_ms"]["p99"] or float("nan") for r in rows], styles.get(enc, "-"), marker="o",
                     label=label)
    robots = sorted({r["robots"] for r in data["results"]})
    for ax in (ax1, ax2):
        ax.set_xscale("log", base=2)
        ax.set_xticks(robots)
        ax.set_xticklabels([str(r) for r in robots])
        ax.set_xlabel("robots (closed loop)")
        ax.grid(True, alpha=0.3)
    ax1.set_ylabel("chunks / s")
    ax1.set_yscale("log")
    ax2.set_ylabel("p99 latency (ms)")
    ax2.set_yscale("log")
    ax2.axhline(100, color="grey", lw=0.8, ls=":")
    ax1.legend(fontsize=7)
    m = data.get("machine", {})
    fig.suptitle("omnid-bench: policy %s, sampler %s, %s s per point; %s cores, load %s" % (
        data.get("policy"), data.get("sampler"), data.get("duration_s"), m.get("cores"),
        m.get("loadavg_start", "").split(" ")[0]), fontsize=9)
    fig.tight_layout()
    fig.savefig(sys.argv[2], dpi=110)


if __name__ == "__main__":
    main()
