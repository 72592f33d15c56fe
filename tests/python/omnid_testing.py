"""Helpers for tests that run the real omnid-server binary: build paths, free ports, a server
started on its own config and stopped with SIGTERM."""
from __future__ import annotations

import os
import pathlib
import re
import signal
import subprocess
import sys
import threading
import time
from typing import List, Optional

REPO = pathlib.Path(__file__).resolve().parents[2]
BUILD = pathlib.Path(os.environ.get("OMNID_BUILD_DIR", REPO / "build"))
BIN = pathlib.Path(os.environ.get("OMNID_BIN_DIR", BUILD / "bin"))
DATA = REPO / "tests" / "data"

if str(BUILD / "python") not in sys.path:
    sys.path.insert(0, str(BUILD / "python"))


def require_binary(name: str) -> pathlib.Path:
    import pytest

    path = BIN / name
    if not path.exists():
        pytest.skip("%s not built (looked in %s; set OMNID_BIN_DIR)" % (name, BIN))
    return path


def write_config(directory: pathlib.Path, policies: List[str], extra: str = "",
                 model_repository: Optional[pathlib.Path] = None) -> pathlib.Path:
    """A server.yaml for the test data: test plugins, tests/data/models, the given policies."""
    directory.mkdir(parents=True, exist_ok=True)
    cfg = directory / "server.yaml"
    repo = model_repository or (DATA / "models")
    pol = ", ".join(str(DATA / "policies" / p) if not os.path.isabs(p) else p for p in policies)
    cfg.write_text(
        "listen: 127.0.0.1:0\n"
        "metrics_listen: 127.0.0.1:0\n"
        f"plugin_dirs: [{BUILD / 'plugins'}, {BUILD / 'tests' / 'plugins'}]\n"
        f"model_repository: {repo}\n"
        f"policies: [{pol}]\n" + extra)
    return cfg


class Server:
    """omnid-server on free ports; `address` and `metrics_port` once it serves."""

    def __init__(self, config: pathlib.Path, args: Optional[List[str]] = None, wait: bool = True):
        self.proc = subprocess.Popen([str(require_binary("omnid-server")), "--config", str(config)] + (args or []),
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        self.lines: List[str] = []
        self.address = ""
        self.metrics_port = -1
        self._serving = threading.Event()
        self._listening = threading.Event()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        if wait:
            self.wait_serving()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))
            m = re.search(r"listening on ([\d.]+):(\d+)(?:, metrics on [\d.]+:(\d+))?", line)
            if m:
                self.address = "%s:%s" % (m.group(1), m.group(2))
                self.metrics_port = int(m.group(3)) if m.group(3) else -1
                self._listening.set()
            if "omnid-server: serving" in line:
                self._serving.set()

    def wait_serving(self, timeout: float = 30.0) -> None:
        deadline = time.time() + timeout
        while time.time() < deadline:
            if self._serving.is_set():
                return
            if self.proc.poll() is not None:
                self._reader.join(timeout=2)
                raise RuntimeError("omnid-server exited %s:\n%s" % (self.proc.returncode, self.output()))
            time.sleep(0.02)
        raise TimeoutError("omnid-server did not start serving:\n" + self.output())

    def output(self) -> str:
        return "\n".join(self.lines)

    def client(self):
        from omnid_client import PolicyClient

        return PolicyClient(self.address)

    def metrics(self) -> str:
        import urllib.request

        with urllib.request.urlopen("http://127.0.0.1:%d/metrics" % self.metrics_port, timeout=5) as r:
            return r.read().decode()

    def metric(self, name: str, **labels: str) -> float:
        """Sum of the samples of `name` whose labels include `labels`."""
        total = 0.0
        for line in self.metrics().splitlines():
            if not line.startswith(name + "{") and not line.startswith(name + " "):
                continue
            if all('%s="%s"' % (k, v) in line for k, v in labels.items()):
                total += float(line.rsplit(" ", 1)[1])
        return total

    def stop(self, timeout: float = 30.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            rc = self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            rc = self.proc.wait()
        self._reader.join(timeout=5)
        return rc
