"""tables.py RESULT.json [...]: omnid-bench results as Markdown table rows (docs/performance.md)."""
import json
import sys


def f(x, nd=1):
    return "-" if x is None else ("%.*f" % (nd, x))


def main():
    print("| policy | sampler | system | enc | R | chunks/s | p50 ms | p95 ms | p99 ms | mean batch (predict) "
          "| server CPU (cores) | client CPU | queue / preprocess / encode / denoise ms |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for path in sys.argv[1:]:
        d = json.load(open(path))
        for r in d["results"]:
            lat = r["latency_ms"]
            ph = r.get("server_phase_ms") or {}
            phases = " / ".join(f(ph.get(k)) for k in ("queue", "preprocess", "encode", "denoise")) if ph else "-"
            print("| %s | %s | %s | %s | %d | %s | %s | %s | %s | %s | %s | %s | %s |" % (
                d["policy"], d["sampler"], r["system"], r["encoding"], r["robots"], f(r["chunks_per_s"]),
                f(lat.get("p50")), f(lat.get("p95")), f(lat.get("p99")), f(r.get("mean_batch_size_all")),
                f(r.get("server_cpu_cores"), 2), f(r.get("client_cpu_cores"), 2), phases))


if __name__ == "__main__":
    main()
