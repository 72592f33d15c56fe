"""deploy/grafana/omnid.json against a live server: Debian's Prometheus scrapes an omnid-server that
serves unary and streaming traffic, errors, an experiment with outcomes and evicted sessions, and
every panel's query returns data."""
from __future__ import annotations

import json
import shutil
import subprocess
import threading
import time
import urllib.parse
import urllib.request

import numpy as np
import pytest

from fleet import free_port
from omnid_testing import DATA, REPO, Server, write_config

grpc = pytest.importorskip("grpc")
DASHBOARD = REPO / "deploy" / "grafana" / "omnid.json"
OBS = [dict(proprio=np.zeros(4, np.float32))] * 2


def query(port: int, expr: str):
    url = f"http://127.0.0.1:{port}/api/v1/query?" + urllib.parse.urlencode({"query": expr})
    with urllib.request.urlopen(url, timeout=5) as r:
        body = json.loads(r.read())
    assert body["status"] == "success", body
    return [s for s in body["data"]["result"] if s["value"][1] not in ("NaN", "+Inf", "-Inf")]


def traffic(server, stop: threading.Event) -> None:
    """Robots until `stop`: unary calls under an experiment with outcomes, sessions that evict one
    another (max_sessions 2), and a call for an unknown policy now and then."""
    c = server.client()
    c.reload()  # a reload, so that the reloads panel has one
    i = 0
    while not stop.is_set():
        c.predict("gab", OBS, seed=i, robot_id=f"r{i % 4}", episode_id=f"e{i}", experiment="gab_split")
        c.report_outcome("gab_split", robot_id=f"r{i % 4}", episode_id=f"e{i}", success=i % 2 == 0)
        if i % 10 == 0:
            sessions = [c.session("gab", robot_id=f"s{k}") for k in range(3)]
            for k, s in enumerate(sessions):
                try:
                    s.predict(OBS[0], seed=k)
                except grpc.RpcError:
                    pass
            for s in sessions:
                s.close()
            try:
                c.predict("nope", OBS)
            except grpc.RpcError:
                pass
        i += 1
        time.sleep(0.05)
    c.close()


def test_every_panel_of_the_dashboard_returns_data(tmp_path):
    prometheus = shutil.which("prometheus")
    if prometheus is None:
        pytest.skip("prometheus not installed (scripts/install-deps.sh installs it)")
    dash = json.loads(DASHBOARD.read_text())
    extra = (f"experiments: [{DATA / 'experiments' / 'gab_split.yaml'}]\noutcomes_db: {tmp_path / 'o.sqlite'}\n"
             "limits: {max_sessions: 2}\n")
    server = Server(write_config(tmp_path / "srv", ["gab.yaml"], extra=extra))
    proc = None
    try:
        port = free_port()
        cfg = tmp_path / "prometheus.yml"
        cfg.write_text("global: {scrape_interval: 1s}\nscrape_configs:\n  - job_name: omnid\n"
                       f"    static_configs: [{{targets: ['127.0.0.1:{server.metrics_port}']}}]\n")
        proc = subprocess.Popen([prometheus, f"--config.file={cfg}", f"--storage.tsdb.path={tmp_path / 'tsdb'}",
                                 f"--web.listen-address=127.0.0.1:{port}"],
                                stdout=open(tmp_path / "prom.log", "w"), stderr=subprocess.STDOUT)
        deadline = time.time() + 60
        while time.time() < deadline:  # two scrapes before the traffic, so that rates have a start
            try:
                if len(query(port, 'up{job="omnid"} == 1')) == 1:
                    break
            except OSError:
                pass
            time.sleep(0.5)
        stop = threading.Event()
        robots = threading.Thread(target=traffic, args=(server, stop), daemon=True)
        robots.start()
        time.sleep(5)
        empty = {}
        deadline = time.time() + 60
        while time.time() < deadline:
            empty = {}
            for p in dash["panels"]:
                for t in p["targets"]:
                    if not query(port, t["expr"]):
                        empty[p["title"]] = t["expr"]
            if not empty:
                break
            time.sleep(1)
        stop.set()
        robots.join(timeout=30)
        assert not empty, empty
        assert len(dash["panels"]) >= 12
    finally:
        if proc is not None:
            proc.terminate()
            proc.wait(timeout=30)
        assert server.stop() == 0
