"""bench/soak.py against the real server for a few seconds: robots in StreamPredict sessions and
hostile unary requests of every kind; every valid request succeeds, every hostile one gets the
code its kind must get, and the server stays up and exits cleanly. (Memory growth over a long run
is measured, not asserted: docs/hardening.md.)"""
from __future__ import annotations

import json
import subprocess

from omnid_testing import BIN, BUILD, REPO, require_binary, write_config


def test_a_short_soak_of_valid_and_hostile_requests(tmp_path):
    require_binary("omnid-server")
    cfg = write_config(tmp_path, ["gcam.yaml", "gab.yaml"])
    out = tmp_path / "soak.json"
    p = subprocess.run(["/usr/bin/python3", str(REPO / "bench" / "soak.py"), "--config", str(cfg), "--policy", "gcam",
                        "--robots", "4", "--duration", "6", "--warmup", "2", "--sample-s", "1", "--hostile", "1",
                        "--server-bin", str(BIN / "omnid-server"), "--python-dir", str(BUILD / "python"),
                        "--json", str(out)], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout + p.stderr
    r = json.loads(out.read_text())
    assert r["ok"] and r["server_alive"] and r["server_exit"] == 0
    assert r["valid_failed"] == 0 and r["valid_ok"] > 0
    assert all(h["wrong"] == 0 for h in r["hostile"].values()), r["hostile"]
    # Each hostile kind was sent alone before the load and got its expected code.
    kinds = {"png_bomb", "jpeg_bomb", "pixel_budget", "long_string", "extra_overflow", "huge_message",
             "bad_policy", "nan_proprio", "wrong_shape"}
    assert set(r["single_hostile"]) == kinds
    assert sum(h["expected"] for h in r["hostile"].values()) > len(kinds)
    assert len(r["samples"]) >= 3 and all(s["rss_mib"] > 0 for s in r["samples"])
