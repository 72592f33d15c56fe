#!/usr/bin/env python3
"""Capacity of one omnid replica per policy: the CPU cost of a chunk (closed-loop robots keep the
server saturated: server CPU seconds / chunks) and the most paced robots it serves with p99 <= the
latency bound and no missed deadline (each robot asks for a chunk every n_action_steps / rate s).

  python3 bench/capacity.py --config config/server.yaml --policies lift lift_gated:ddim:10 \
      --json runs/capacity.json

A policy may carry a sampler (POLICY:KIND:STEPS...). Prints a markdown table (docs/deploy.md's
"Capacity"), and robots per core = 1 / (CPU s per chunk x chunks per robot-second), the
throughput bound, beside the measured latency-bound count."""
from __future__ import annotations

import argparse
import json
import pathlib
import subprocess
import sys
import tempfile

REPO = pathlib.Path(__file__).resolve().parents[1]


def bench(args, policy: str, sampler: str, robots, extra) -> list:
    with tempfile.NamedTemporaryFile(suffix=".json") as f:
        cmd = [str(args.bench), "--config", args.config, "--policy", policy, "--robots",
               *[str(r) for r in robots], "--duration", str(args.duration), "--systems", "omnid",
               "--encodings", "raw", "--json", f.name, *extra]
        if sampler:
            cmd += ["--sampler", sampler]
        print("capacity:", " ".join(cmd[1:]), file=sys.stderr, flush=True)
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
        return json.loads(pathlib.Path(f.name).read_text())["results"]


def measure(args, spec: str) -> dict:
    policy, _, sampler = spec.partition(":")
    sat = bench(args, policy, sampler, [args.saturate], [])[0]
    cpu_s = sat["server_cpu_cores"] / sat["chunks_per_s"]
    row = {"policy": policy, "sampler": sampler or "(policy's)", "chunks_per_s": sat["chunks_per_s"],
           "server_cpu_cores": sat["server_cpu_cores"], "cpu_ms_per_chunk": 1000 * cpu_s,
           "peak_rss_mib": sat.get("server_peak_rss_mib"), "paced": []}
    best = 0
    for r in args.paced_robots:
        p = bench(args, policy, sampler, [r], ["--paced", "--rate-hz", str(args.rate_hz)])[0]
        ok = p["errors"] == 0 and p["deadline_misses"] == 0 and p["latency_ms"]["p99"] <= args.p99_ms
        row["paced"].append({"robots": r, "p99_ms": p["latency_ms"]["p99"], "misses": p["deadline_misses"],
                             "errors": p["errors"], "server_cpu_cores": p["server_cpu_cores"],
                             "deadline_s": p["deadline_s"], "ok": ok})
        if not ok:
            break
        best = r
    row["max_paced_robots"] = best
    row["chunk_period_s"] = row["paced"][0]["deadline_s"]
    row["robots_per_core_throughput"] = row["chunk_period_s"] / cpu_s
    return row


def table(rows, args) -> str:
    out = [f"| policy | sampler | CPU ms / chunk | chunks/s (2 cores, saturated) | robots per core (throughput) "
           f"| paced robots at {args.rate_hz:g} Hz, p99 <= {args.p99_ms:g} ms, 0 misses | peak RSS MiB |",
           "|---|---|---|---|---|---|---|"]
    for r in rows:
        tried = max(p["robots"] for p in r["paced"])
        hit = f"{r['max_paced_robots']}" + ("" if r["paced"][-1]["ok"] is False else f" (all {tried} tried)")
        out.append(f"| {r['policy']} | {r['sampler']} | {r['cpu_ms_per_chunk']:.2f} | {r['chunks_per_s']:.0f} | "
                   f"{r['robots_per_core_throughput']:.0f} | {hit} | {r['peak_rss_mib']:.0f} |")
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", default=str(REPO / "config" / "server.yaml"))
    ap.add_argument("--policies", nargs="+", required=True, help="POLICY[:SAMPLER]")
    ap.add_argument("--bench", default=str(REPO / "build" / "bin" / "omnid-bench"))
    ap.add_argument("--duration", type=float, default=6)
    ap.add_argument("--saturate", type=int, default=16, help="closed-loop robots for the CPU cost")
    ap.add_argument("--paced-robots", type=int, nargs="+", default=[4, 8, 16, 32, 48, 64, 96, 128])
    ap.add_argument("--rate-hz", type=float, default=10)
    ap.add_argument("--p99-ms", type=float, default=100)
    ap.add_argument("--json")
    args = ap.parse_args()
    rows = [measure(args, spec) for spec in args.policies]
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps({"rows": rows, "args": vars(args)}, indent=2) + "\n")
    print(table(rows, args))


if __name__ == "__main__":
    main()
