"""Control quality at the latency a loaded host really has (docs/realtime.md, "Under load"): four
omnid-sim robots run episodes with --latency measured (each request's own wall-clock latency
charges control steps: the robot keeps moving while the server thinks) beside L paced robots of
omnid-bench (real camera frames, fresh seeds, a chunk every 0.8 s each with that deadline) on the
same server, for each load L and switch strategy; then the table.

    PYTHONPATH=build/python /usr/bin/python3 bench/realtime_load.py --policy lift_dit_cm_gated \\
        --loads 0,64,128 --strategies naive,rtc --episodes 25 --out docs/results/realtime/load

Each (L, strategy) cell writes its rollout JSON and the load's omnid-bench JSON; a cell that exists
is kept. Pause other jobs first: the figures are timings of this host."""
from __future__ import annotations

import argparse
import json
import os
import pathlib
import signal
import subprocess
import sys
import tempfile
import time

REPO = pathlib.Path(__file__).resolve().parents[1]
BUILD = pathlib.Path(os.environ.get("OMNID_BUILD_DIR", REPO / "build"))
sys.path.insert(0, str(BUILD / "python"))
sys.path.insert(0, str(REPO / "tests" / "python"))
sys.path.insert(0, str(REPO / "bench"))

from realtime import loopback_config  # noqa: E402


def percentile(xs, q):
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(q * len(xs)))] if xs else float("nan")


def rollout(a, address, strategy, out: pathlib.Path) -> dict:
    cmd = [str(BUILD / "bin" / "omnid-sim"), "rollout", "--task", a.task, "--episodes", str(a.episodes),
           "--parallel", str(a.robots), "--quiet", "--seed", str(a.seed), "--server", address, "--policy", a.policy,
           "--image-encoding", "png", "--latency", f"measured:{a.scale:g}", "--async", strategy,
           "--json", str(out) + ".tmp"]
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        raise SystemExit(f"omnid-sim failed:\n{p.stderr[-2000:]}")
    os.replace(str(out) + ".tmp", out)
    return json.loads(out.read_text())


def cell(a, server, load: int, strategy: str, out: pathlib.Path) -> dict:
    path = out / f"L{load}_{strategy}.json"
    if path.exists():
        return json.loads(path.read_text())
    bench = None
    bench_json = out / f"L{load}_{strategy}.bench.json"
    if load > 0:
        bench = subprocess.Popen([str(BUILD / "bin" / "omnid-bench"), "--server", server.address, "--server-pid",
                                  str(server.proc.pid), "--policy", a.policy, "--systems", "omnid", "--encodings", "png",
                                  "--robots", str(load), "--paced", "--duration", str(a.load_s), "--warmup", "3",
                                  "--json", str(bench_json)],
                                 stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        time.sleep(8)  # its frames rendered, its robots started and warm
    t0 = time.monotonic()
    r = rollout(a, server.address, strategy, path)
    took = time.monotonic() - t0
    load_result = None
    if bench is not None:
        _, err = bench.communicate(timeout=a.load_s + 120)
        if bench.returncode != 0:
            raise SystemExit(f"omnid-bench failed:\n{err[-2000:]}")
        b = json.loads(bench_json.read_text())["results"][0]
        load_result = {"chunks_per_s": b["chunks_per_s"], "deadline_misses": b.get("deadline_misses"),
                       "chunks": b["chunks"], "p99_ms": b["latency_ms"]["p99"]}
        if took > a.load_s:
            print(f"  note: the rollouts took {took:.0f} s, longer than the load's {a.load_s} s", flush=True)
    steps = [d for e in r["per_episode"] for d in e["latency_steps"]]
    row = dict(load=load, strategy=strategy, successes=r["successes"], episodes=r["episodes"],
               latency_ms=r["latency_ms"], steps_mean=sum(steps) / max(1, len(steps)),
               steps_p99=percentile(steps, 0.99), steps_max=max(steps) if steps else 0,
               boundary_jerk_m=r["mean_boundary_jerk_m"], rollout_s=took, load_bench=load_result)
    r["load_row"] = row
    path.write_text(json.dumps(r, indent=1))
    return r


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--config", default=str(REPO / "config" / "server.yaml"))
    ap.add_argument("--policy", default="lift_dit_cm_gated")
    ap.add_argument("--task", default="lift")
    ap.add_argument("--loads", default="0,64,128")
    ap.add_argument("--strategies", default="naive,rtc")
    ap.add_argument("--robots", type=int, default=4, help="the measured robots (omnid-sim --parallel)")
    ap.add_argument("--episodes", type=int, default=25)
    ap.add_argument("--seed", type=int, default=20000)
    ap.add_argument("--scale", type=float, default=1.0, help="--latency measured:SCALE")
    ap.add_argument("--load-s", type=int, default=300, help="seconds each load runs (longer than the rollouts)")
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    out = pathlib.Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    from omnid_testing import Server

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        server = Server(loopback_config(pathlib.Path(a.config), pathlib.Path(tmp)))
        try:
            for load in [int(x) for x in a.loads.split(",")]:
                for s in a.strategies.split(","):
                    r = cell(a, server, load, s, out)
                    row = r["load_row"]
                    rows.append(row)
                    lb = row["load_bench"]
                    print(f"L={load} {s}: {row['successes']}/{row['episodes']}, latency p50 {row['latency_ms']['p50']:.0f} "
                          f"p99 {row['latency_ms']['p99']:.0f} ms, steps mean {row['steps_mean']:.2f} max {row['steps_max']}, "
                          f"boundary jerk {100 * row['boundary_jerk_m']:.1f} cm"
                          + (f"; load {lb['chunks_per_s']:.0f} chunks/s, {lb['deadline_misses']} of {lb['chunks']} late"
                             if lb else ""), flush=True)
        finally:
            server.stop()
    (out / "table.json").write_text(json.dumps(rows, indent=1))
    print(f"wrote {out / 'table.json'}")


if __name__ == "__main__":
    signal.signal(signal.SIGINT, signal.default_int_handler)
    main()
