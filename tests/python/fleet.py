"""A fleet on loopback for tests: PostgreSQL (initdb + pg_ctl in a temp folder, as the unprivileged
`postgres` user when run as root), omnid replicas on the shared outcome store, and HAProxy
rendered from deploy/haproxy/haproxy.cfg in front of them."""
from __future__ import annotations

import glob
import os
import pathlib
import re
import shutil
import socket
import subprocess
import tempfile
import time
from typing import List

from omnid_testing import BUILD, DATA, REPO, Server


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def pg_bin(name: str) -> str:
    found = sorted(glob.glob(f"/usr/lib/postgresql/*/bin/{name}"))
    return found[-1] if found else ""


class Postgres:
    """A throwaway PostgreSQL cluster on 127.0.0.1:port, trust authentication, database `omnid`."""

    def __init__(self):
        # Its own folder under /tmp: pytest's are private to root, and the server runs as postgres.
        root = pathlib.Path(tempfile.mkdtemp(prefix="omnid-pg-"))
        self.dir = root / "pgdata"
        self.port = free_port()
        self.root = root
        as_root = os.geteuid() == 0
        self.prefix = ["runuser", "-u", "postgres", "--"] if as_root else []
        if as_root:
            shutil.chown(root, "postgres")
        self._run(pg_bin("initdb"), "-D", str(self.dir), "--auth=trust", "-U", "postgres", "--no-sync")
        self._run(pg_bin("pg_ctl"), "-D", str(self.dir), "-l", str(root / "pg.log"), "-w", "-o",
                  f"-p {self.port} -k {root} -c listen_addresses=127.0.0.1 -c fsync=on", "start")
        self._run(pg_bin("createdb"), "-h", "127.0.0.1", "-p", str(self.port), "-U", "postgres", "omnid")
        self.dsn = f"host=127.0.0.1 port={self.port} dbname=omnid user=postgres"

    def _run(self, *cmd):
        subprocess.run(self.prefix + list(cmd), check=True, capture_output=True, timeout=120)

    def stop(self):
        subprocess.run(self.prefix + [pg_bin("pg_ctl"), "-D", str(self.dir), "-m", "fast", "-w", "stop"],
                       capture_output=True, timeout=60)
        shutil.rmtree(self.root, ignore_errors=True)


def replica_config(d: pathlib.Path, dsn: str, experiment: pathlib.Path, refresh_s: float = 0.2) -> pathlib.Path:
    d.mkdir(parents=True, exist_ok=True)
    cfg = d / "server.yaml"
    cfg.write_text(
        "listen: 127.0.0.1:0\n"
        "metrics_listen: 127.0.0.1:0\n"
        "health_agent_listen: 127.0.0.1:0\n"
        f"plugin_dirs: [{BUILD / 'plugins'}, {BUILD / 'tests' / 'plugins'}]\n"
        f"model_repository: {DATA / 'models'}\n"
        f"policies: [{DATA / 'policies' / 'gab.yaml'}]\n"
        f"experiments: [{experiment}]\n"
        f"outcomes: {{backend: postgres, dsn: \"{dsn}\", refresh_s: {refresh_s}}}\n")
    return cfg


def agent_port(server: Server) -> int:
    for line in server.lines:
        m = re.search(r"health agent on (\d+)", line)
        if m:
            return int(m.group(1))
    raise RuntimeError("no health agent port in:\n" + server.output())


class HAProxy:
    """deploy/haproxy/haproxy.cfg with this fleet's listen port and replicas."""

    def __init__(self, root: pathlib.Path, replicas: List[Server]):
        self.port = free_port()
        text = (REPO / "deploy" / "haproxy" / "haproxy.cfg").read_text()
        text = text.replace("bind 0.0.0.0:50051", f"bind 127.0.0.1:{self.port}")
        servers = "".join(
            f"  server omnid-{i} {r.address} proto h2 check agent-check agent-addr 127.0.0.1 "
            f"agent-port {agent_port(r)}\n" for i, r in enumerate(replicas))
        text = re.sub(r"(?m)^  server-template .*\n", servers, text)
        self.cfg = root / "haproxy.cfg"
        self.cfg.write_text(text)
        check = subprocess.run(["haproxy", "-c", "-f", str(self.cfg)], capture_output=True, text=True)
        if check.returncode != 0:
            raise RuntimeError(check.stdout + check.stderr)
        self.log = open(root / "haproxy.log", "w")
        self.proc = subprocess.Popen(["haproxy", "-f", str(self.cfg)], stdout=self.log, stderr=subprocess.STDOUT)
        self.address = f"127.0.0.1:{self.port}"
        deadline = time.time() + 10
        while time.time() < deadline:
            try:
                socket.create_connection(("127.0.0.1", self.port), timeout=0.2).close()
                return
            except OSError:
                time.sleep(0.05)
        raise RuntimeError("haproxy did not start")

    def stop(self):
        self.proc.terminate()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        self.log.close()


def have_fleet_tools() -> str:
    """'' when PostgreSQL and HAProxy are installed, else what is missing."""
    missing = [n for n in ("initdb", "pg_ctl", "createdb") if not pg_bin(n)]
    if shutil.which("haproxy") is None:
        missing.append("haproxy")
    return ", ".join(missing)
