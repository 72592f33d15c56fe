"""deploy/prometheus/ against live replicas: Debian's prometheus scrapes two omnid-servers with the
shipped rules, and a fleet rule (outcomes per arm summed over replicas) reads what both replicas
were told. The rule files themselves are also checked by promtool here (check + unit tests)."""
from __future__ import annotations

import json
import pathlib
import re
import shutil
import subprocess
import time
import urllib.parse
import urllib.request

import numpy as np
import pytest

from fleet import free_port
from omnid_testing import DATA, REPO, Server, write_config

grpc = pytest.importorskip("grpc")
PROM = REPO / "deploy" / "prometheus"


def need(tool: str) -> str:
    path = shutil.which(tool)
    if path is None:
        pytest.skip(tool + " not installed (scripts/install-deps.sh installs prometheus)")
    return path


def test_promtool_checks_the_shipped_config_and_rules():
    promtool = need("promtool")
    for args in (["check", "config", str(PROM / "prometheus.yml")], ["check", "rules", str(PROM / "rules.yml")],
                 ["test", "rules", str(PROM / "rules_test.yml")]):
        r = subprocess.run([promtool] + args, capture_output=True, text=True, cwd=PROM, timeout=60)
        assert r.returncode == 0, r.stdout + r.stderr


def query(port: int, expr: str):
    url = f"http://127.0.0.1:{port}/api/v1/query?" + urllib.parse.urlencode({"query": expr})
    with urllib.request.urlopen(url, timeout=5) as r:
        body = json.loads(r.read())
    assert body["status"] == "success", body
    return body["data"]["result"]


def test_a_fleet_rule_sums_two_replicas(tmp_path):
    prometheus = need("prometheus")
    replicas = [Server(write_config(tmp_path / f"r{i}", ["gab.yaml"],
                                    extra=f"experiments: [{DATA / 'experiments' / 'gab_bandit.yaml'}]\n"))
                for i in range(2)]
    proc = None
    try:
        told = {}  # arm -> outcomes reported, over both replicas
        for i, r in enumerate(replicas):
            c = r.client()
            for k in range(5 + 3 * i):  # 5 on one replica, 8 on the other
                robot, episode = f"robot-{i}-{k}", "ep"
                c.predict("gab", [dict(proprio=np.zeros(4, np.float32))] * 2, robot_id=robot, episode_id=episode,
                          experiment="gab_bandit")
                out = c.report_outcome("gab_bandit", robot_id=robot, episode_id=episode, success=k % 2 == 0)
                told[out["arm"]] = told.get(out["arm"], 0) + 1
            c.close()
        text = (PROM / "prometheus.yml").read_text()
        targets = ", ".join(f'"127.0.0.1:{r.metrics_port}"' for r in replicas)
        text = re.sub(r"targets: \[.*\]", f"targets: [{targets}]", text)
        text = text.replace("scrape_interval: 5s", "scrape_interval: 1s").replace(
            "evaluation_interval: 5s", "evaluation_interval: 1s")
        cfg = tmp_path / "prometheus.yml"
        cfg.write_text(text)
        shutil.copy(PROM / "rules.yml", tmp_path / "rules.yml")
        port = free_port()
        log = open(tmp_path / "prometheus.log", "w")
        proc = subprocess.Popen([prometheus, f"--config.file={cfg}", f"--storage.tsdb.path={tmp_path / 'tsdb'}",
                                 f"--web.listen-address=127.0.0.1:{port}"], stdout=log, stderr=subprocess.STDOUT)
        deadline, got = time.time() + 60, {}
        while time.time() < deadline:
            try:
                got = {s["metric"]["arm"]: float(s["value"][1])
                       for s in query(port, 'omnid:experiment_outcomes:sum{experiment="gab_bandit"}')}
                up = query(port, 'up{job="omnid"} == 1')
                if got == told and len(up) == 2:
                    break
            except OSError:
                pass
            time.sleep(0.5)
        assert got == told, ((tmp_path / "prometheus.log").read_text()[-2000:], got, told)
        assert sum(got.values()) == 13
        inflight = query(port, "omnid:inflight_requests:sum")
        assert inflight and float(inflight[0]["value"][1]) == 0
    finally:
        if proc is not None:
            proc.terminate()
            proc.wait(timeout=30)
        for r in replicas:
            r.stop()
