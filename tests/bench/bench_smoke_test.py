"""ctest omnid_bench_smoke: omnid-bench for R=1,2, 1 s per point, against the Gaussian experts.

    bench_smoke_test.py OMNID_BENCH SERVER_YAML

Checks that the JSON carries every field docs/performance.md reads, for all three systems (omnid,
omnid --no-batching, the PyTorch-eager server) and both encodings, and that the plot is written.
No timing thresholds.
"""
import json
import os
import subprocess
import sys
import tempfile


def main():
    bench, config = sys.argv[1], sys.argv[2]
    with tempfile.TemporaryDirectory() as tmp:
        out_json = os.path.join(tmp, "bench.json")
        out_png = os.path.join(tmp, "bench.png")
        cmd = [bench, "--config", config, "--robots", "1,2", "--duration", "1", "--warmup", "0.1",
               "--seeds", "1", "--frames", "2", "--json", out_json, "--plot", out_png]
        p = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, timeout=100)
        sys.stderr.write(p.stderr)
        assert p.returncode == 0, "omnid-bench exited %d" % p.returncode
        printed = json.loads(p.stdout)
        written = json.load(open(out_json))
        assert os.path.getsize(out_png) > 1000, "no plot written"
        assert printed.get("plot") == out_png, printed.get("plot")
    assert printed["results"] == written["results"]
    d = printed
    for key in ("machine", "policy", "experts", "sampler", "mode", "duration_s", "robots", "results", "ratios",
                "observation_bytes"):
        assert key in d, key
    assert d["policy"] == "gab" and [e["name"] for e in d["experts"]] == ["ga", "gb"]
    seen = set()
    for r in d["results"]:
        seen.add((r["system"], r["encoding"], r["robots"]))
        for key in ("chunks", "chunks_per_s", "errors", "latency_ms", "server_cpu_cores", "mean_batch_size",
                    "mean_batch_size_all", "server_phase_ms"):
            assert key in r, (key, r)
        assert r["errors"] == 0, r
        assert r["chunks"] > 0, r
        for q in ("p50", "p95", "p99"):
            assert r["latency_ms"][q] > 0, r
        assert r["server_cpu_cores"] is not None and r["server_cpu_cores"] >= 0, r
        if r["system"] == "torch":
            assert r["mean_batch_size"] is None
        else:
            assert set(r["mean_batch_size"]) == {"ga", "gb"}, r
            assert r["mean_batch_size_all"] >= 1.0, r
            assert r["server_phase_ms"]["total"] > 0, r
        if r["system"] == "nobatch":
            assert r["mean_batch_size_all"] == 1.0, r
    want = {(s, e, n) for s in ("omnid", "nobatch", "torch") for e in ("raw", "png") for n in (1, 2)}
    assert seen == want, sorted(want - seen)
    assert len(d["ratios"]) == 4
    for row in d["ratios"]:
        assert row["omnid_vs_nobatch"] > 0 and row["omnid_vs_torch"] > 0, row
    print("bench_smoke: ok (%d points)" % len(d["results"]))


if __name__ == "__main__":
    main()
