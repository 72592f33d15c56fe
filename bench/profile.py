"""The per-stage profile of a chunk (docs/performance.md, "Where a chunk's time goes"): B robots in
lockstep (every round, each sends its next frame and all wait for all, so the engine sees batches
of B and no stage overlaps another round's), real omnid-sim frames that move between rounds, and
the server's own stage timers (omnid_stage_seconds_total) read before and after.

    PYTHONPATH=build/python /usr/bin/python3 bench/profile.py --config config/server.yaml \
        --policy lift_dit_cm_gated --batch 1,16 [--rounds 40] [--mode stream|unary] [--json F]

For each batch size it prints the wall milliseconds per chunk of every stage (decode, prepare:
resize and point clouds, plan, each expert's encode, each gate, each expert's denoising calls,
vjp, sampler: composition and steps, result, map and respond: the protobuf mapping), what is left
of the server's CPU (gRPC's wire decode and transport, and threads waiting), and for each expert's
encode and denoise its arithmetic floor: the FLOPs per row (omnid-bench-expert counts them from
expert.yaml) over this machine's measured GEMM peak on 2 threads."""
from __future__ import annotations

import argparse
import json
import os
import pathlib
import re
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request

import numpy as np
import yaml

REPO = pathlib.Path(__file__).resolve().parents[1]
BUILD = pathlib.Path(os.environ.get("OMNID_BUILD_DIR", REPO / "build"))
sys.path.insert(0, str(BUILD / "python"))
sys.path.insert(0, str(REPO / "tests" / "python"))


def frames(n_robots: int, rounds: int):
    """Per robot, per round: a real lift frame (tests/data/recorded/frames.npz), rolled a few
    pixels per round so that consecutive frames differ as a moving camera's do."""
    from recorded_chunks import RECORDED, observation

    f = dict(np.load(RECORDED / "frames.npz"))
    out = []
    for r in range(n_robots):
        seq = []
        for k in range(rounds + 2):
            o = observation(f, (r + k) % 5)
            for view in o["views"].values():
                view["rgb"] = np.roll(view["rgb"], (k % 7) - 3, axis=1)
            seq.append(o)
        out.append(seq)
    return out


def scrape(port: int) -> dict:
    text = urllib.request.urlopen(f"http://127.0.0.1:{port}/metrics", timeout=10).read().decode()
    stages = {}
    for m in re.finditer(r'omnid_stage_seconds_total\{policy="([^"]*)",stage="([^"]*)"\} ([0-9.e+-]+)', text):
        stages[(m.group(1), m.group(2))] = float(m.group(3))
    return stages


def cpu_seconds(pid: int) -> float:
    fields = pathlib.Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def run_rounds(client, policy, seqs, rounds, mode, image_encoding):
    """Every round each robot sends one frame; returns the number of chunks."""
    n = len(seqs)
    sessions = [client.session(policy, robot_id=f"profile-{r}", episode_id="e") for r in range(n)] \
        if mode == "stream" else None
    errors = []

    def one(r, k):
        try:
            if sessions is not None:
                sessions[r].predict(seqs[r][k + 1], seed=1000 * r + k, image_encoding=image_encoding)
            else:
                client.predict(policy, [seqs[r][k], seqs[r][k + 1]], seed=1000 * r + k,
                               robot_id=f"profile-{r}", image_encoding=image_encoding)
        except Exception as e:  # noqa: BLE001 -- reported below
            errors.append(repr(e))

    for k in range(rounds):
        ts = [threading.Thread(target=one, args=(r, k)) for r in range(n)]
        for t in ts:
            t.start()
        for t in ts:
            t.join()
    if sessions:
        for s in sessions:
            s.close()
    if errors:
        raise RuntimeError(f"{len(errors)} calls failed, first: {errors[0]}")
    return n * rounds


def expert_flops(model_dir: pathlib.Path, batch: int) -> dict:
    """omnid-bench-expert's FLOP counts per row and the GEMM peak, for a dp_native expert."""
    bench = BUILD / "bin" / "omnid-bench-expert"
    if not (model_dir / "expert.yaml").exists() or not bench.exists():
        return {}
    if "dp_native" not in (model_dir / "expert.yaml").read_text():
        return {}
    p = subprocess.run([str(bench), "--expert", str(model_dir), "--batches", str(batch), "--min-time", "0.2"],
                       capture_output=True, text=True, timeout=600)
    return json.loads(p.stdout) if p.returncode == 0 else {}


def profile(args, batch: int, seqs) -> dict:
    from omnid_testing import Server

    cfg = yaml.safe_load(pathlib.Path(args.config).read_text())
    base = pathlib.Path(args.config).resolve().parent
    for key in ("model_repository",):
        cfg[key] = str((base / cfg[key]).resolve())
    cfg["plugin_dirs"] = [str((base / p).resolve()) for p in cfg.get("plugin_dirs", [])] + [str(BUILD / "plugins")]
    cfg["policies"] = [str((base / p).resolve()) for p in cfg["policies"]]
    for key in ("experiments", "outcomes_db", "outcomes"):
        cfg.pop(key, None)
    cfg["listen"], cfg["metrics_listen"] = "127.0.0.1:0", "127.0.0.1:0"
    with tempfile.TemporaryDirectory() as tmp:
        path = pathlib.Path(tmp) / "server.yaml"
        path.write_text(yaml.safe_dump(cfg))
        server = Server(path)
        try:
            client = server.client()
            run_rounds(client, args.policy, seqs, 3, args.mode, args.encoding)  # warm up
            before, cpu0, t0 = scrape(server.metrics_port), cpu_seconds(server.proc.pid), time.time()
            chunks = run_rounds(client, args.policy, seqs, args.rounds, args.mode, args.encoding)
            wall = time.time() - t0
            after, cpu1 = scrape(server.metrics_port), cpu_seconds(server.proc.pid)
            desc = client.describe(args.policy)
            client.close()
        finally:
            server.stop()
    stages = {s: (after.get((p, s), 0.0) - before.get((p, s), 0.0)) * 1000 / chunks
              for (p, s) in after if p == args.policy}
    out = {"batch": batch, "chunks": chunks, "wall_ms_per_round": 1000 * wall / args.rounds,
           "server_cpu_ms_per_chunk": 1000 * (cpu1 - cpu0) / chunks, "stage_ms_per_chunk": stages,
           "experts": {}}
    sampler = desc["sampler"]
    evals = int(sampler.get("steps") or 1)
    if sampler.get("kind") in ("edm", "flow") and sampler.get("method", "heun") == "heun":
        evals = 2 * evals - (1 if sampler.get("kind") == "edm" else 0)
    for e in desc["experts"]:
        fl = expert_flops(pathlib.Path(cfg["model_repository"]) / e["model"], batch)
        if not fl:
            continue
        peak = fl["gemm_peak_gflops"]["threads_2"]
        frames_per_chunk = 1 if args.mode == "stream" else desc["n_obs_steps"]
        out["experts"][e["name"]] = {
            "model": e["model"], "gemm_peak_gflops_2_threads": peak, "denoise_evals": evals,
            "encode_floor_ms": fl["encode_mflop_per_row"] / desc["n_obs_steps"] * frames_per_chunk / peak,
            "denoise_floor_ms": fl["step_mflop_per_row"] * evals / peak}
    return out


def table(r: dict) -> str:
    lines = [f"batch {r['batch']}: server CPU {r['server_cpu_ms_per_chunk']:.2f} ms per chunk, "
             f"{r['wall_ms_per_round']:.1f} ms per round",
             "| stage | ms per chunk (wall) | floor ms | x floor |", "|---|---|---|---|"]
    total = 0.0
    for stage, ms in sorted(r["stage_ms_per_chunk"].items(), key=lambda kv: -kv[1]):
        floor = ""
        kind, _, expert = stage.partition("/")
        e = r["experts"].get(expert)
        if e and kind in ("encode", "denoise"):
            f = e[f"{kind}_floor_ms"]
            floor = f"{f:.3f} | {ms / f:.1f}" if f > 0 else ""
        lines.append(f"| {stage} | {ms:.3f} | {floor or ' | '} |")
        total += ms
    lines.append(f"| (stages' sum) | {total:.3f} | | |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--config", default=str(REPO / "config" / "server.yaml"))
    ap.add_argument("--policy", required=True)
    ap.add_argument("--batch", default="1,16", help="robots in lockstep, comma-separated")
    ap.add_argument("--rounds", type=int, default=40)
    ap.add_argument("--mode", choices=("stream", "unary"), default="stream")
    ap.add_argument("--encoding", choices=("raw", "png"), default="raw")
    ap.add_argument("--json")
    args = ap.parse_args()
    results = []
    for b in [int(x) for x in args.batch.split(",")]:
        r = profile(args, b, frames(b, args.rounds + 3))
        results.append(r)
        print(table(r), flush=True)
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps({"policy": args.policy, "mode": args.mode,
                                                        "encoding": args.encoding, "results": results}, indent=2))


if __name__ == "__main__":
    main()
