"""The operator's pages on the metrics port (server/service/status_pages.h), against the real
server and in a real browser (Debian's headless Chromium): the experiment page shows the numbers
GetExperiment gives, its pictures are there, a robot id with markup is shown as text, the page
follows new outcomes within 5 s; with tokens the pages need one, and a robot-prefixed token sees
only its robots."""
from __future__ import annotations

import hashlib
import os
import pathlib
import re
import shutil
import subprocess
import time
import urllib.error
import urllib.request

import numpy as np
import pytest

from omnid_testing import DATA, Server, write_config

CHROMIUM = shutil.which("chromium")
OBS = [dict(proprio=np.zeros(4, np.float32))] * 2
MARKUP = '<script>alert("x")</script>&<b>bold</b>'


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    d = tmp_path_factory.mktemp("pages")
    extra = (f"experiments: [{DATA / 'experiments' / 'gab_split.yaml'}]\n"
             f"outcomes_db: {d / 'outcomes.sqlite'}\n")
    s = Server(write_config(d, ["gab.yaml"], extra=extra))
    c = s.client()
    for i in range(12):
        robot = MARKUP if i == 0 else f"robot-{i}"
        r = c.predict("gab", OBS, seed=i, robot_id=robot, episode_id="e1", experiment="gab_split")
        c.report_outcome("gab_split", robot_id=robot, episode_id="e1", success=i % 3 != 0, reward=0.5)
    yield s, c
    c.close()
    assert s.stop() == 0


def get(port: int, path: str, token: str = "") -> tuple[int, str]:
    req = urllib.request.Request(f"http://127.0.0.1:{port}{path}")
    if token:
        req.add_header("authorization", "Bearer " + token)
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            return r.status, r.read().decode()
    except urllib.error.HTTPError as e:
        return e.code, e.read().decode()


def browser(url: str, out_dir: pathlib.Path, name: str) -> str:
    """The page's DOM after Chromium rendered it, and a screenshot in out_dir."""
    if CHROMIUM is None:
        pytest.skip("chromium not installed (scripts/install-deps.sh installs it)")
    flags = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
             "--disable-background-networking", "--disable-component-update", "--disable-sync",
             f"--user-data-dir={out_dir / ('profile-' + name)}", "--window-size=1100,1400"]
    subprocess.run([CHROMIUM, *flags, f"--screenshot={out_dir / (name + '.png')}", url],
                   capture_output=True, timeout=60)
    p = subprocess.run([CHROMIUM, *flags, "--dump-dom", url], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr[-2000:]
    keep = os.environ.get("OMNID_SCREENSHOT_DIR")  # docs/operations/*.png come from here
    if keep and (out_dir / (name + ".png")).exists():
        shutil.copy(out_dir / (name + ".png"), pathlib.Path(keep) / (name + ".png"))
    return p.stdout


def arm_row(dom: str, arm: str) -> list[str]:
    row = re.search(r"<tr><td><span[^>]*>■</span> " + arm + r"[^<]*</td>(.*?)</tr>", dom)
    assert row, f"no row for arm {arm}"
    return re.findall(r"<td[^>]*>([^<]*)</td>", row.group(1))


def test_the_experiment_page_shows_get_experiments_numbers_in_a_browser(server, tmp_path):
    s, c = server
    report = c.get_experiment("gab_split")
    dom = browser(f"http://127.0.0.1:{s.metrics_port}/experiments/gab_split", tmp_path, "experiment")
    assert len(report["arms"]) == 2
    for name, arm in report["arms"].items():
        cells = arm_row(dom, name)
        assert int(cells[0]) == arm["episodes"] and int(cells[1]) == arm["successes"]
        assert abs(float(cells[2]) - arm["success_rate"]) < 1e-3
        low, high = (float(x) for x in cells[3].strip("[]").split(","))
        assert abs(low - arm["ci95"][0]) < 1e-3 and abs(high - arm["ci95"][1]) < 1e-3
    assert '<svg id="posterior"' in dom and "<polyline" in dom and '<svg id="share"' in dom
    assert (tmp_path / "experiment.png").stat().st_size > 10_000


def test_the_status_page_shows_a_robot_id_with_markup_as_text(server, tmp_path):
    s, _ = server
    dom = browser(f"http://127.0.0.1:{s.metrics_port}/status", tmp_path, "status")
    assert "<script>" not in dom and "<b>bold</b>" not in dom
    assert "&lt;script&gt;alert(\"x\")&lt;/script&gt;&amp;&lt;b&gt;bold&lt;/b&gt;" in dom
    assert "robot-3" in dom and "gab_split" in dom and "denoise/ga" in dom


def test_the_page_follows_a_new_outcome_within_five_seconds(server):
    s, c = server
    c.predict("gab", OBS, seed=99, robot_id="late-robot", episode_id="e9", experiment="gab_split")
    before = get(s.metrics_port, "/experiments/gab_split")[1]
    c.report_outcome("gab_split", robot_id="late-robot", episode_id="e9", success=True, reward=1.0)
    t0 = time.time()
    while time.time() - t0 < 5:
        page = get(s.metrics_port, "/experiments/gab_split")[1]
        if page != before and 'content="2"' in page:
            break
        time.sleep(0.2)
    total = sum(int(m) for m in re.findall(r'<td class="n">(\d+)</td><td class="n">\d+</td><td class="n">0\.', page))
    assert total == 13, page[:2000]


def test_unknown_pages_and_experiments_are_404_and_the_root_redirects(server):
    s, _ = server
    assert get(s.metrics_port, "/experiments/nope")[0] == 404
    assert get(s.metrics_port, "/statusx")[0] == 404
    req = urllib.request.Request(f"http://127.0.0.1:{s.metrics_port}/")
    opener = urllib.request.build_opener(urllib.request.HTTPRedirectHandler())
    with opener.open(req, timeout=10) as r:
        assert r.url.endswith("/status")


@pytest.fixture(scope="module")
def secured(tmp_path_factory):
    d = tmp_path_factory.mktemp("pages_auth")
    tokens = d / "tokens.yaml"
    sha = lambda t: hashlib.sha256(t.encode()).hexdigest()  # noqa: E731
    tokens.write_text("tokens:\n"
                      f"  - {{name: ops, sha256: {sha('ops-secret')}, scopes: [admin, predict, report]}}\n"
                      f"  - {{name: lab, sha256: {sha('lab-secret')}, scopes: [predict], robot_prefix: lab-a-}}\n")
    extra = (f"experiments: [{DATA / 'experiments' / 'gab_split.yaml'}]\noutcomes_db: {d / 'o.sqlite'}\n"
             f"auth: {{tokens: {tokens}}}\n")
    s = Server(write_config(d, ["gab.yaml"], extra=extra))
    from omnid_client import PolicyClient

    ops = PolicyClient(s.address, token="ops-secret")
    for robot in ("lab-a-1", "lab-b-1"):
        ops.predict("gab", OBS, seed=1, robot_id=robot, episode_id="e")
    ops.close()
    yield s
    assert s.stop() == 0


def test_with_tokens_the_pages_need_one_and_a_prefix_hides_other_robots(secured):
    port = secured.metrics_port
    assert get(port, "/status")[0] == 401
    assert get(port, "/status", "wrong")[0] == 401
    assert get(port, "/metrics")[0] == 200  # Prometheus scrapes without a token
    code, page = get(port, "/status", "ops-secret")
    assert code == 200 and "lab-a-1" in page and "lab-b-1" in page
    code, page = get(port, "/status", "lab-secret")
    assert code == 200 and "lab-a-1" in page and "lab-b-1" not in page
    assert get(port, "/experiments/gab_split", "lab-secret")[0] == 403  # predict scope only
    assert get(port, "/experiments/gab_split", "ops-secret")[0] == 200


def test_status_pages_false_turns_them_off(tmp_path):
    s = Server(write_config(tmp_path, ["gab.yaml"], extra="status_pages: false\n"))
    try:
        assert get(s.metrics_port, "/status")[0] == 404
        assert get(s.metrics_port, "/metrics")[0] == 200
    finally:
        assert s.stop() == 0
