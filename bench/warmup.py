"""The first request after readiness against the steady state (docs/operations.md, "Readiness after
warm-up"): for each policy a fresh server (its warm-up on, or off with --no-warmup), `omnid-cli
health --wait`'s condition (SERVING), then one request on real omnid-sim frames, then --steady more;
prints first / median latency per policy.

    PYTHONPATH=build/python /usr/bin/python3 bench/warmup.py [--policies a,b] [--no-warmup] [--json F]
"""
from __future__ import annotations

import argparse
import json
import pathlib
import statistics
import sys
import tempfile
import time

import yaml

REPO = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "bench"))
sys.path.insert(0, str(REPO / "tests" / "python"))
from realtime import loopback_config  # noqa: E402


def measure(config: pathlib.Path, policy: str, steady: int, warmup: bool) -> dict:
    import numpy as np
    from omnid_testing import Server
    from recorded_chunks import RECORDED, observation

    frames = dict(np.load(RECORDED / "frames.npz"))
    cfg = yaml.safe_load(config.read_text())
    cfg["warmup"] = warmup
    with tempfile.TemporaryDirectory() as tmp:
        path = pathlib.Path(tmp) / "server.yaml"
        path.write_text(yaml.safe_dump(cfg))
        t0 = time.time()
        server = Server(path)  # returns once it prints "serving": after its warm-up
        ready_s = time.time() - t0
        try:
            c = server.client()
            assert c.health() == "SERVING"
            times = []
            for k in range(steady + 1):
                obs = [observation(frames, (k + i) % 5) for i in (0, 1)]
                t = time.perf_counter()
                c.predict(policy, obs, seed=k, robot_id=f"warm-{k % 4}")
                times.append(1000 * (time.perf_counter() - t))
            c.close()
        finally:
            server.stop()
    median = statistics.median(times[1:])
    return {"policy": policy, "warmup": warmup, "ready_s": ready_s, "first_ms": times[0],
            "steady_median_ms": median, "first_over_median": times[0] / median}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--config", default=str(REPO / "config" / "server.yaml"))
    ap.add_argument("--policies", default="", help="comma-separated (default: every shipped policy)")
    ap.add_argument("--steady", type=int, default=20)
    ap.add_argument("--no-warmup", action="store_true")
    ap.add_argument("--json")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        config = loopback_config(pathlib.Path(a.config), pathlib.Path(tmp))
        policies = a.policies.split(",") if a.policies else sorted(
            yaml.safe_load(p.read_text())["name"] for d in yaml.safe_load(config.read_text())["policies"]
            for p in (sorted(pathlib.Path(d).glob("*.yaml")) if pathlib.Path(d).is_dir() else [pathlib.Path(d)]))
        rows = []
        for p in policies:
            r = measure(config, p, a.steady, not a.no_warmup)
            rows.append(r)
            print(f"{p}: first {r['first_ms']:.1f} ms, steady median {r['steady_median_ms']:.1f} ms, "
                  f"x{r['first_over_median']:.2f} (ready after {r['ready_s']:.1f} s)", flush=True)
    if a.json:
        pathlib.Path(a.json).write_text(json.dumps(rows, indent=1))
    worst = max(rows, key=lambda r: r["first_over_median"])
    print(f"worst: {worst['policy']} x{worst['first_over_median']:.2f}")


if __name__ == "__main__":
    main()
