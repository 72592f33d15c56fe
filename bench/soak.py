#!/usr/bin/env python3
"""Soak: R robots send valid and hostile requests to one omnid-server for a while; the server's
resident memory is sampled throughout, and every answer is checked.

  python3 bench/soak.py --config config/server.yaml --policy lift --sampler ddim:10 \
      --robots 32 --duration 1800 --warmup 120 --json runs/soak.json --plot docs/hardening/soak.png

Each robot runs a StreamPredict session (a new one every --episode-chunks chunks, so the
session table churns) and, between chunks, with probability --hostile, one hostile unary request
of a kind drawn in turn:

  png_bomb       a 200-byte PNG declaring 60000 x 60000 pixels     INVALID_ARGUMENT
  jpeg_bomb      the same as a JPEG header                          INVALID_ARGUMENT
  pixel_budget   2000 x 2000 PNG headers in every view: over the budget INVALID_ARGUMENT
  long_string    a robot_id of max_string_bytes + 1                 INVALID_ARGUMENT
  extra_overflow an `extra` shape whose product overflows int64     INVALID_ARGUMENT
  huge_message   a message over limits.max_request_bytes            RESOURCE_EXHAUSTED
  bad_policy     a policy that does not exist                        NOT_FOUND
  nan_proprio    proprio with NaN                                    INVALID_ARGUMENT
  wrong_shape    proprio one value too long                          INVALID_ARGUMENT

A valid request that fails, a hostile one answered with another code (or OK), or a server that
exits fails the run (exit status 1). After --warmup seconds, the resident set (VmRSS) is sampled
every --sample-s; the report gives its growth from the first post-warm-up sample to the last
(and to the maximum), and, measured on the same server before the load starts, each hostile kind's
latency alone and the peak-RSS (VmHWM) it adds. tests/python/test_soak.py runs it for seconds;
docs/hardening.md gives a 30-minute run.
"""
from __future__ import annotations

import argparse
import json
import pathlib
import random
import struct
import subprocess
import sys
import threading
import time
import zlib

import numpy as np

REPO = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "clients" / "python"))


def png_header_only(width: int, height: int) -> bytes:
    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\x00" * 25))
            + chunk(b"IEND", b""))


def jpeg_header_only(width: int, height: int) -> bytes:
    sof = b"\xff\xc0" + struct.pack(">HBHHB", 17, 8, height, width, 3) + b"\x01\x11\x00\x02\x11\x00\x03\x11\x00"
    return b"\xff\xd8" + sof + b"\xff\xd9"


def status_kb(pid: int, key: str) -> int:
    for line in pathlib.Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(key + ":"):
            return int(line.split()[1])
    return 0


class Soak:
    def __init__(self, args, pb, grpc, address, pid, describe):
        self.args, self.pb, self.grpc, self.pid = args, pb, grpc, pid
        self.address = address
        self.describe = describe
        self.lock = threading.Lock()
        self.valid_ok = self.valid_failed = 0
        self.hostile = {}       # kind -> {"expected": n, "wrong": n}
        self.failures = []      # the first few unexpected answers
        self.stop = threading.Event()
        self.kinds = [k for k in args.kinds.split(",") if k]
        for k in self.kinds:
            if k not in self.KINDS:
                raise SystemExit(f"--kinds: unknown kind '{k}' (of {','.join(self.KINDS)})")

    # ---- requests -------------------------------------------------------------------------
    def observation(self, rng: np.random.Generator):
        pb, o = self.pb, self.pb.Observation()
        o.proprio.extend(rng.uniform(-0.2, 0.2, self.describe["proprio_dim"]).astype(np.float32).tolist())
        for cam, (rgb, depth, h, w) in self.describe["views"].items():
            v = o.views[cam]
            v.intrinsics.fx = v.intrinsics.fy = 80.0
            v.intrinsics.cx, v.intrinsics.cy = (w - 1) / 2, (h - 1) / 2
            v.extrinsics.extend([1, 0, 0, 0.9, 0, -1, 0, 0, 0, 0, -1, 0.6, 0, 0, 0, 1])
            if rgb:
                v.rgb.encoding = pb.IMAGE_ENCODING_RGB8
                v.rgb.width, v.rgb.height = w, h
                v.rgb.data = rng.integers(0, 256, (h, w, 3), dtype=np.uint8).tobytes()
            if depth:
                v.depth.encoding = pb.DEPTH_ENCODING_FLOAT32_M
                v.depth.width, v.depth.height = w, h
                v.depth.data = rng.uniform(0.5, 1.5, (h, w)).astype(np.float32).tobytes()
        return o

    def valid_request(self, rng, robot: str):
        r = self.pb.PredictRequest(policy=self.args.policy, robot_id=robot, seed=int(rng.integers(1 << 31)))
        if self.args.sampler:
            kind, _, steps = self.args.sampler.partition(":")
            r.sampler.kind = kind
            if steps:
                r.sampler.steps = int(steps)
        for _ in range(self.describe["n_obs_steps"]):
            r.observations.append(self.observation(rng))
        return r

    KINDS = ["png_bomb", "jpeg_bomb", "pixel_budget", "long_string", "extra_overflow", "huge_message",
             "bad_policy", "nan_proprio", "wrong_shape"]

    def hostile_request(self, kind: str, rng, robot: str):
        pb, codes = self.pb, self.grpc.StatusCode
        r = self.valid_request(rng, robot)
        views = list(self.describe["views"])
        if kind in ("png_bomb", "jpeg_bomb"):
            data = png_header_only(60000, 60000) if kind == "png_bomb" else jpeg_header_only(60000, 60000)
            enc = pb.IMAGE_ENCODING_PNG if kind == "png_bomb" else pb.IMAGE_ENCODING_JPEG
            for o in r.observations:
                v = o.views[views[0] if views else "front"]
                v.rgb.Clear()
                v.rgb.encoding, v.rgb.data = enc, data
            return r, codes.INVALID_ARGUMENT
        if kind == "pixel_budget":  # each view within max_image_side, all of them over the budget
            for o in r.observations:
                for cam in views:
                    v = o.views[cam]
                    v.rgb.Clear()
                    v.rgb.encoding, v.rgb.data = pb.IMAGE_ENCODING_PNG, png_header_only(2000, 2000)
            return r, codes.INVALID_ARGUMENT
        if kind == "long_string":
            r.robot_id = "r" * (self.args.max_string_bytes + 1)
            return r, codes.INVALID_ARGUMENT
        if kind == "extra_overflow":
            r.observations[-1].extra["t"].shape.extend([2 ** 62, 2 ** 62, 4])
            r.observations[-1].extra["t"].values.extend([1.0])
            return r, codes.INVALID_ARGUMENT
        if kind == "huge_message":
            r.observations[-1].extra["pad"].values.extend(np.zeros(self.args.max_request_bytes // 4 + 1024,
                                                                     np.float32).tolist())
            return r, codes.RESOURCE_EXHAUSTED
        if kind == "bad_policy":
            r.policy = "no_such_policy"
            return r, codes.NOT_FOUND
        if kind == "nan_proprio":
            r.observations[-1].proprio[0] = float("nan")
            return r, codes.INVALID_ARGUMENT
        if kind == "wrong_shape":
            r.observations[-1].proprio.append(0.0)
            return r, codes.INVALID_ARGUMENT
        raise ValueError(kind)

    # ---- answers --------------------------------------------------------------------------
    def fail(self, text: str) -> None:
        with self.lock:
            if len(self.failures) < 20:
                self.failures.append(text)

    def send_hostile(self, channel, kind, rng, robot) -> float:
        req, want = self.hostile_request(kind, rng, robot)
        # Serialized before the clock starts: the time is the transport's and the server's.
        data = req.SerializeToString()
        predict = channel.unary_unary("/omnid.v1.PolicyService/Predict", request_serializer=None,
                                      response_deserializer=None)
        t0 = time.monotonic()
        try:
            predict(data, timeout=self.args.timeout_s)
            got = "OK"
        except self.grpc.RpcError as e:
            got = e.code()
        elapsed = time.monotonic() - t0
        with self.lock:
            h = self.hostile.setdefault(kind, {"expected": 0, "wrong": 0})
            h["expected" if got == want else "wrong"] += 1
        if got != want:
            self.fail(f"{kind}: got {got}, wanted {want}")
        return elapsed

    def robot(self, index: int) -> None:
        grpc, rng = self.grpc, np.random.default_rng(index)
        from omnid.v1 import policy_pb2_grpc
        channel = grpc.insecure_channel(self.address, options=[("grpc.max_send_message_length", -1)])
        stub = policy_pb2_grpc.PolicyServiceStub(channel)
        chooser = random.Random(index)
        episode = 0
        while not self.stop.is_set():
            robot = f"soak-{index}"
            episode += 1
            reqs = [self.valid_request(rng, robot) for _ in range(self.args.episode_chunks)]
            for q in reqs:
                q.episode_id = f"e{episode}"
            try:
                for _ in stub.StreamPredict(iter(reqs), timeout=self.args.timeout_s * len(reqs)):
                    with self.lock:
                        self.valid_ok += 1
            except grpc.RpcError as e:
                with self.lock:
                    self.valid_failed += 1
                self.fail(f"valid session: {e.code()} {e.details()}")
            if chooser.random() < self.args.hostile:
                self.send_hostile(channel, self.kinds[chooser.randrange(len(self.kinds))], rng, robot)
        channel.close()


def median_growth(after: list) -> dict:
    if not after:
        return {}
    k = max(1, len(after) // 5)
    first = float(np.median([s["rss_mib"] for s in after[:k]]))
    last = float(np.median([s["rss_mib"] for s in after[-k:]]))
    return {"rss_mib_median_first_fifth": first, "rss_mib_median_last_fifth": last,
            "rss_growth_median_pct": 100 * (last - first) / first}


def describe_policy(pb, stub, policy: str) -> dict:
    d = stub.DescribePolicy(pb.DescribePolicyRequest(policy=policy), timeout=10)
    views = {c.name: (c.rgb, c.depth, c.height or 84, c.width or 84) for c in d.cameras}
    return {"n_obs_steps": max(1, d.n_obs_steps), "proprio_dim": d.proprio_dim, "views": views}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", required=True, help="the server.yaml to serve")
    ap.add_argument("--policy", required=True)
    ap.add_argument("--sampler", default="", help="KIND:STEPS for every valid request (default: the policy's)")
    ap.add_argument("--robots", type=int, default=32)
    ap.add_argument("--duration", type=float, default=60, help="seconds of load after warm-up")
    ap.add_argument("--warmup", type=float, default=20)
    ap.add_argument("--sample-s", type=float, default=5)
    ap.add_argument("--hostile", type=float, default=0.5, help="chance of a hostile request after each session")
    ap.add_argument("--episode-chunks", type=int, default=4, help="chunks per StreamPredict session")
    ap.add_argument("--kinds", default=",".join(Soak.KINDS), help="the hostile kinds to send, comma-separated")
    ap.add_argument("--timeout-s", type=float, default=60)
    ap.add_argument("--max-string-bytes", type=int, default=256, help="the server's limits.max_string_bytes")
    ap.add_argument("--max-request-bytes", type=int, default=32 << 20, help="the server's limits.max_request_bytes")
    ap.add_argument("--server-bin", default=str(REPO / "build" / "bin" / "omnid-server"))
    ap.add_argument("--python-dir", default=str(REPO / "build" / "python"), help="where omnid/v1 stubs are")
    ap.add_argument("--json", help="write the report here")
    ap.add_argument("--plot", help="FILE.png: RSS against time")
    args = ap.parse_args()
    sys.path.insert(0, args.python_dir)
    import grpc
    from omnid.v1 import policy_pb2 as pb, policy_pb2_grpc

    server = subprocess.Popen([args.server_bin, "--config", args.config], stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True)
    address, lines = "", []
    for line in server.stdout:
        lines.append(line)
        if "listening on" in line and not address:
            address = line.split("listening on")[1].split(",")[0].strip()
        if "omnid-server: serving" in line:
            break
    if not address:
        print("".join(lines), file=sys.stderr)
        return 1
    threading.Thread(target=lambda: [lines.append(x) for x in server.stdout], daemon=True).start()
    stub = policy_pb2_grpc.PolicyServiceStub(grpc.insecure_channel(address))
    soak = Soak(args, pb, grpc, address, server.pid, describe_policy(pb, stub, args.policy))

    # Each hostile kind alone, on the idle server after a few valid requests.
    rng = np.random.default_rng(0)
    for _ in range(4):
        stub.Predict(soak.valid_request(rng, "probe"), timeout=args.timeout_s)
    single = {}
    big = grpc.insecure_channel(address, options=[("grpc.max_send_message_length", -1)])
    for kind in Soak.KINDS:
        hwm0 = status_kb(server.pid, "VmHWM")
        elapsed = soak.send_hostile(big, kind, rng, "probe")
        single[kind] = {"ms": 1000 * elapsed, "peak_rss_added_mib": (status_kb(server.pid, "VmHWM") - hwm0) / 1024}
        print(f"soak: {kind:15s} rejected in {single[kind]['ms']:.1f} ms, peak RSS +{single[kind]['peak_rss_added_mib']:.1f} MiB",
              file=sys.stderr)

    threads = [threading.Thread(target=soak.robot, args=(i,), daemon=True) for i in range(args.robots)]
    start = time.monotonic()
    for t in threads:
        t.start()
    samples = []
    end = start + args.warmup + args.duration
    while time.monotonic() < end and server.poll() is None:
        time.sleep(min(args.sample_s, max(0.0, end - time.monotonic())))
        if server.poll() is not None:
            break
        t = time.monotonic() - start
        samples.append({"t_s": round(t, 1), "rss_mib": status_kb(server.pid, "VmRSS") / 1024,
                        "valid_ok": soak.valid_ok})
        with soak.lock:
            print(f"soak: {t:7.0f} s  RSS {samples[-1]['rss_mib']:.1f} MiB  valid {soak.valid_ok} ok "
                  f"{soak.valid_failed} failed  hostile {sum(h['expected'] for h in soak.hostile.values())}",
                  file=sys.stderr, flush=True)
    soak.stop.set()
    for t in threads:
        t.join(timeout=args.timeout_s * args.episode_chunks + 10)
    alive = server.poll() is None
    after = [s for s in samples if s["t_s"] >= args.warmup] or samples[-1:]
    base = after[0]["rss_mib"] if after else 0
    report = {
        "policy": args.policy, "sampler": args.sampler or "(policy's)", "robots": args.robots,
        "duration_s": args.duration, "warmup_s": args.warmup, "server_alive": alive,
        "valid_ok": soak.valid_ok, "valid_failed": soak.valid_failed, "hostile": soak.hostile,
        "rss_mib_after_warmup": base, "rss_mib_last": after[-1]["rss_mib"] if after else 0,
        "rss_mib_max_after_warmup": max((s["rss_mib"] for s in after), default=0),
        "single_hostile": single, "failures": soak.failures, "samples": samples,
    }
    report["rss_growth_pct"] = 100 * (report["rss_mib_last"] - base) / base if base else 0
    # Hostile requests in flight (a 32 MiB message) make single samples jump: compare the medians
    # of the first and the last fifth of the post-warm-up samples as well.
    report.update(median_growth(after))
    report["rss_growth_max_pct"] = 100 * (report["rss_mib_max_after_warmup"] - base) / base if base else 0
    wrong = sum(h["wrong"] for h in soak.hostile.values())
    report["ok"] = alive and soak.valid_failed == 0 and wrong == 0 and soak.valid_ok > 0
    if alive:
        server.terminate()
        report["server_exit"] = server.wait(timeout=60)
        report["ok"] = report["ok"] and report["server_exit"] == 0
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps(report, indent=2))
    if args.plot and samples:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(figsize=(7, 3.2))
        ax.plot([s["t_s"] / 60 for s in samples], [s["rss_mib"] for s in samples])
        ax.axvline(args.warmup / 60, color="gray", ls="--", lw=1)
        ax.set_xlabel("minutes"), ax.set_ylabel("server RSS (MiB)")
        ax.set_title(f"soak: {args.robots} robots, {args.policy}, valid + hostile requests")
        ax.set_ylim(0, max(s["rss_mib"] for s in samples) * 1.15)
        fig.tight_layout()
        fig.savefig(args.plot, dpi=110)
    summary = {k: report.get(k) for k in ("ok", "valid_ok", "valid_failed", "rss_mib_after_warmup", "rss_mib_last",
                                          "rss_growth_pct", "rss_growth_max_pct", "rss_growth_median_pct",
                                          "server_alive")}
    summary["hostile"] = {k: v["expected"] for k, v in soak.hostile.items()}
    summary["hostile_wrong"] = wrong
    summary["single_hostile_max_ms"] = max(v["ms"] for v in single.values())
    summary["single_hostile_max_peak_rss_added_mib"] = max(v["peak_rss_added_mib"] for v in single.values())
    print(json.dumps(summary, indent=2))
    if soak.failures:
        print("soak: unexpected answers:\n  " + "\n  ".join(soak.failures), file=sys.stderr)
    return 0 if report["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
