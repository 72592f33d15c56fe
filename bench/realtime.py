"""Success and boundary jerk against the delay D, per async strategy (docs/realtime.md): omnid-sim
rollouts with --latency fixed:D on paired seeds through one server, 50 episodes a cell by default;
resumable (a cell whose JSON exists is kept); then the table and the plots.

    PYTHONPATH=build/python /usr/bin/python3 bench/realtime.py --policy lift_dit_cm_gated \
        --task lift --delays 0,2,4,6,8 --strategies naive,weighted_average,ensemble,inpaint,rtc,bid \
        --out docs/results/realtime/lift_dit_cm_gated [--episodes 50] [--seed 20000] [--parallel 2]

D = 0 is stop-the-world (--latency none), the same for every strategy. The plots: success and
boundary jerk (the largest change of the commanded grip point across a chunk switch, mean over
episodes) against D, one line per strategy, the within-chunk jerk dashed."""
from __future__ import annotations

import argparse
import json
import math
import os
import pathlib
import subprocess
import sys
import tempfile

import yaml

REPO = pathlib.Path(__file__).resolve().parents[1]
BUILD = pathlib.Path(os.environ.get("OMNID_BUILD_DIR", REPO / "build"))
sys.path.insert(0, str(BUILD / "python"))
sys.path.insert(0, str(REPO / "tests" / "python"))


def loopback_config(config: pathlib.Path, tmp: pathlib.Path) -> pathlib.Path:
    cfg = yaml.safe_load(config.read_text())
    base = config.resolve().parent
    cfg["model_repository"] = str((base / cfg["model_repository"]).resolve())
    cfg["plugin_dirs"] = [str((base / p).resolve()) for p in cfg.get("plugin_dirs", [])] + [str(BUILD / "plugins")]
    cfg["policies"] = [str((base / p).resolve()) for p in cfg["policies"]]
    for key in ("experiments", "outcomes_db", "outcomes"):
        cfg.pop(key, None)
    cfg["listen"], cfg["metrics_listen"] = "127.0.0.1:0", "127.0.0.1:0"
    out = tmp / "server.yaml"
    out.write_text(yaml.safe_dump(cfg))
    return out


def run_cell(address: str, a, delay: int, strategy: str, out: pathlib.Path) -> dict:
    if out.exists():
        return json.loads(out.read_text())
    cmd = [str(BUILD / "bin" / "omnid-sim"), "rollout", "--task", a.task, "--robot", a.robot,
           "--variant", a.variant, "--episodes", str(a.episodes), "--parallel", str(a.parallel), "--quiet",
           "--seed", str(a.seed), "--server", address, "--policy", a.policy, "--json", str(out) + ".tmp"]
    if delay > 0:
        cmd += ["--latency", f"fixed:{delay}", "--async", strategy]
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        raise SystemExit(f"omnid-sim failed ({' '.join(cmd)}):\n{p.stderr[-2000:]}")
    os.replace(str(out) + ".tmp", out)
    return json.loads(out.read_text())


def cells(a, address: str):
    out = pathlib.Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    todo = [(0, "stop_the_world")] + [(d, s) for d in a.delays if d > 0 for s in a.strategies]
    for i, (d, s) in enumerate(todo):
        r = run_cell(address, a, d, s, out / f"D{d}_{s}.json")
        rows.append(dict(delay=d, strategy=s, successes=r["successes"], episodes=r["episodes"],
                         boundary_jerk_m=r.get("mean_boundary_jerk_m", 0.0),
                         within_jerk_m=r.get("mean_within_jerk_m", 0.0),
                         latency_p50_ms=r["latency_ms"]["p50"], mean_length=r["mean_episode_length"]))
        print(f"[{i + 1}/{len(todo)}] D={d} {s}: {r['successes']}/{r['episodes']}, boundary jerk "
              f"{rows[-1]['boundary_jerk_m'] * 100:.2f} cm, within {rows[-1]['within_jerk_m'] * 100:.2f} cm, "
              f"p50 {rows[-1]['latency_p50_ms']:.1f} ms", flush=True)
    return rows


def plot(rows, a, path: pathlib.Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    base = next(r for r in rows if r["delay"] == 0)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    for s in a.strategies:
        pts = [base] + sorted((r for r in rows if r["strategy"] == s), key=lambda r: r["delay"])
        ds = [r["delay"] for r in pts]
        ax1.plot(ds, [100 * r["successes"] / r["episodes"] for r in pts], marker="o", label=s)
        line, = ax2.plot(ds[1:], [100 * r["boundary_jerk_m"] for r in pts[1:]], marker="o", label=s)
        ax2.plot(ds[1:], [100 * r["within_jerk_m"] for r in pts[1:]], ls="--", color=line.get_color(), alpha=0.5)
    ax1.set_xlabel("delay D (control steps of 0.1 s)")
    ax1.set_ylabel(f"success (% of {base['episodes']} episodes)")
    ax1.set_title(f"{a.policy} on {a.task} ({a.robot}, {a.variant})")
    ax1.legend(fontsize=8)
    ax2.set_xlabel("delay D (control steps of 0.1 s)")
    ax2.set_ylabel("jerk (cm): boundary solid, within chunk dashed")
    ax2.set_title("largest change of the commanded grip point")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--config", default=str(REPO / "config" / "server.yaml"))
    ap.add_argument("--policy", required=True)
    ap.add_argument("--task", default="lift")
    ap.add_argument("--robot", default="gripper")
    ap.add_argument("--variant", default="nominal")
    ap.add_argument("--delays", default="0,2,4,6,8")
    ap.add_argument("--strategies", default="naive,weighted_average,ensemble,inpaint,rtc,bid")
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--seed", type=int, default=20000)
    ap.add_argument("--parallel", type=int, default=2)
    ap.add_argument("--server", help="HOST:PORT of a running server (default: start one)")
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    a.delays = [int(x) for x in a.delays.split(",")]
    a.strategies = a.strategies.split(",")
    if a.server:
        rows = cells(a, a.server)
    else:
        from omnid_testing import Server

        with tempfile.TemporaryDirectory() as tmp:
            server = Server(loopback_config(pathlib.Path(a.config), pathlib.Path(tmp)))
            try:
                rows = cells(a, server.address)
            finally:
                server.stop()
    out = pathlib.Path(a.out)
    (out / "table.json").write_text(json.dumps(rows, indent=1))
    plot(rows, a, out / "realtime.png")
    print(f"wrote {out / 'table.json'} and {out / 'realtime.png'}")


if __name__ == "__main__":
    main()
