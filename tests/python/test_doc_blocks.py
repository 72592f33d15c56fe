"""The docs run as written: every ```sh / ```bash and ```python block of README.md and the pages a
newcomer follows (docs/hardening.md, docs/python.md, docs/lerobot.md), in the page's order, as a
reader would run them: shell blocks each in bash -euo pipefail (a server a block starts with `&`
keeps running for the blocks after it, and is stopped when the page is done), Python blocks one
after the other in one interpreter. A block preceded by `<!-- doc-test: skip: REASON -->` is
skipped with the reason shown (pytest -rs).

README.md and docs/python.md run in the checkout (their quick start must leave it as it was:
no file appears or changes); the other pages in a scratch folder with links to the checkout's
build/, config/, training/, tests/ and scripts/."""
from __future__ import annotations

import dataclasses
import json
import os
import pathlib
import re
import signal
import socket
import subprocess
import sys
import tempfile
import threading
from typing import Dict, List, Optional

import pytest

from omnid_testing import BUILD, REPO, require_binary

IN_CHECKOUT = {"README.md", "docs/python.md"}
PAGES = ["README.md", "docs/hardening.md", "docs/python.md", "docs/lerobot.md"]
LINKS = ["build", "config", "training", "tests", "scripts", "clients", "proto", "omnid_train"]
QUICK_START_PORTS = (50051, 9464)


@dataclasses.dataclass
class Block:
    page: str
    line: int
    lang: str  # "sh" or "python"
    code: str
    skip: str = ""

    @property
    def id(self) -> str:
        return f"{self.page}:{self.line}"


def blocks(page: str) -> List[Block]:
    lines = (REPO / page).read_text().split("\n")
    out, i = [], 0
    while i < len(lines):
        m = re.match(r"^```(\w*)\s*$", lines[i])
        if not m:
            i += 1
            continue
        j = i + 1
        while not lines[j].startswith("```"):
            j += 1
        lang = {"sh": "sh", "bash": "sh", "python": "python"}.get(m.group(1))
        if lang:
            k = i - 1
            while k >= 0 and not lines[k].strip():
                k -= 1
            skip = re.match(r"<!-- doc-test: skip: (.*) -->", lines[k].strip()) if k >= 0 else None
            out.append(Block(page, i + 1, lang, "\n".join(lines[i + 1:j]) + "\n", skip.group(1) if skip else ""))
        i = j + 1
    return out


ALL = [b for p in PAGES for b in blocks(p)]

PY_RUNNER = r'''
import contextlib, io, json, sys, traceback
ns = {"__name__": "__doc__"}
for line in sys.stdin:
    req = json.loads(line)
    out = io.StringIO()
    ok = True
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
        try:
            exec(compile(req["code"], req["name"], "exec"), ns)
        except BaseException:
            ok = False
            traceback.print_exc()
    sys.__stdout__.write(json.dumps({"ok": ok, "output": out.getvalue()}) + "\n")
    sys.__stdout__.flush()
'''


def environment() -> Dict[str, str]:
    env = dict(os.environ)
    env["PATH"] = "/usr/bin:/bin:" + env.get("PATH", "")
    env["PYTHONPATH"] = os.pathsep.join([str(BUILD / "python"), str(REPO / "training")])
    env.pop("OMNID_STATE_DIR", None)
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    return env


class Page:
    """One page's session: its working folder, the shell blocks' process groups, one interpreter."""

    def __init__(self, page: str):
        self.page = page
        self.failed = ""
        self._scratch: Optional[tempfile.TemporaryDirectory] = None
        if page in IN_CHECKOUT:
            self.cwd = REPO
        else:
            self._scratch = tempfile.TemporaryDirectory(prefix="omnid_doc_")
            self.cwd = pathlib.Path(self._scratch.name)
            for name in LINKS:
                target = BUILD if name == "build" else REPO / name
                if target.exists():
                    os.symlink(target, self.cwd / name)
        self.groups: List[int] = []
        self.logs: List[pathlib.Path] = []
        self.py: Optional[subprocess.Popen] = None

    def sh(self, b: Block, timeout: float = 900) -> str:
        log = pathlib.Path(tempfile.mkstemp(prefix="omnid_doc_sh_", suffix=".log")[1])
        self.logs.append(log)
        with open(log, "w") as f:
            p = subprocess.Popen(["bash", "-euo", "pipefail", "-c", b.code], cwd=self.cwd, env=environment(),
                                 stdout=f, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                 start_new_session=True)
            self.groups.append(p.pid)  # background jobs stay in this group
            try:
                rc = p.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                rc = -1
        out = log.read_text()
        if rc != 0:
            raise AssertionError(f"{b.id} exited {rc}:\n{b.code}\n--- output ---\n{out}")
        return out

    def python(self, b: Block, timeout: float = 600) -> str:
        if self.py is None:
            self.py = subprocess.Popen([sys.executable if sys.executable.startswith("/usr/bin") else "/usr/bin/python3",
                                        "-c", PY_RUNNER], cwd=self.cwd, env=environment(), text=True,
                                       stdin=subprocess.PIPE, stdout=subprocess.PIPE, start_new_session=True)
        assert self.py.stdin and self.py.stdout
        self.py.stdin.write(json.dumps({"code": b.code, "name": b.id}) + "\n")
        self.py.stdin.flush()
        reply: List[str] = []
        reader = threading.Thread(target=lambda: reply.append(self.py.stdout.readline()), daemon=True)
        reader.start()
        reader.join(timeout)
        if not reply or not reply[0]:
            raise AssertionError(f"{b.id}: no answer within {timeout} s (or the interpreter died)")
        r = json.loads(reply[0])
        if not r["ok"]:
            raise AssertionError(f"{b.id} raised:\n{b.code}\n--- output ---\n{r['output']}")
        return r["output"]

    def close(self) -> str:
        if self.py is not None:
            self.py.kill()
            self.py.wait()
        for g in self.groups:
            for sig in (signal.SIGTERM, signal.SIGKILL):
                try:
                    os.killpg(g, sig)
                except ProcessLookupError:
                    break
                for _ in range(100):
                    try:
                        os.killpg(g, 0)
                    except ProcessLookupError:
                        break
                    threading.Event().wait(0.05)
        out = "\n".join(log.read_text() for log in self.logs if log.exists())
        for log in self.logs:
            log.unlink(missing_ok=True)
        if self._scratch is not None:
            self._scratch.cleanup()
        return out


def checkout_state() -> str:
    """Tracked changes and untracked files, ignored ones included (what a quick start could leave)."""
    r = subprocess.run(["git", "status", "--porcelain", "--ignored", "--untracked-files=all"], cwd=REPO,
                       capture_output=True, text=True)
    keep = [line for line in r.stdout.splitlines()
            if not re.search(r"(^|/)(build[^/]*|runs|__pycache__|\.pytest_cache)(/|$)", line[3:])]
    return "\n".join(keep)


_open: Dict[str, Page] = {}
_before: Dict[str, str] = {}


def page_for(b: Block) -> Page:
    for name in [n for n in _open if n != b.page]:
        finish(name)
    if b.page not in _open:
        if b.page in IN_CHECKOUT:
            for port in QUICK_START_PORTS:
                with socket.socket() as s:
                    if s.connect_ex(("127.0.0.1", port)) == 0:
                        pytest.skip(f"127.0.0.1:{port} is taken; the quick start needs it free")
            _before[b.page] = checkout_state()
        _open[b.page] = Page(b.page)
    return _open[b.page]


def finish(name: str) -> None:
    page = _open.pop(name)
    output = page.close()
    if name in _before and not page.failed:
        after = checkout_state()
        assert after == _before.pop(name), f"{name} left files in the checkout:\n{after}\n--- output ---\n{output}"


@pytest.fixture(scope="module", autouse=True)
def close_pages():
    yield
    for name in list(_open):
        finish(name)


@pytest.fixture(scope="module", autouse=True)
def binaries():
    require_binary("omnid-server")
    require_binary("omnid-cli")
    if BUILD.resolve() != (REPO / "build").resolve() and not (REPO / "build").exists():
        pytest.skip("the docs name build/; OMNID_BUILD_DIR points elsewhere")


@pytest.mark.parametrize("block", ALL, ids=[b.id for b in ALL])
def test_doc_block(block: Block):
    if block.skip:
        pytest.skip(block.skip)
    page = page_for(block)
    if page.failed:
        pytest.skip(f"an earlier block of {block.page} failed ({page.failed})")
    try:
        if block.lang == "sh":
            page.sh(block)
        else:
            page.python(block)
    except BaseException:
        page.failed = block.id
        raise


def test_the_pages_have_blocks_to_run():
    counts = {p: sum(1 for b in ALL if b.page == p and not b.skip) for p in PAGES}
    assert all(counts.values()), counts
