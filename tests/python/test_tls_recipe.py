"""docs/hardening.md's certificate recipe, run as written (the block after "<!-- test: tls-recipe
-->"), makes certificates every client connects with over mTLS: the Python client, omnid-cli
(health, list, describe, predict), omnid-sim (rollout, sweep, ab) and omnid-bench; a client dialing an
address the certificate does not name connects with --server-name; a plaintext client is told the
server may want --ca."""
from __future__ import annotations

import json
import re
import shutil
import subprocess

import numpy as np
import pytest

from omnid_testing import REPO, Server, require_binary, write_config

grpc = pytest.importorskip("grpc")


def recipe() -> str:
    text = (REPO / "docs" / "hardening.md").read_text()
    m = re.search(r"<!-- test: tls-recipe -->\s*```sh\n(.*?)```", text, re.S)
    assert m, "docs/hardening.md has no tls-recipe block"
    return m.group(1)


@pytest.fixture(scope="module")
def certs(tmp_path_factory):
    if shutil.which("openssl") is None:
        pytest.skip("openssl not installed")
    d = tmp_path_factory.mktemp("recipe")
    subprocess.run(["bash", "-euo", "pipefail", "-c", recipe()], cwd=d, check=True, capture_output=True)
    return d


@pytest.fixture(scope="module")
def server(certs, tmp_path_factory):
    d = tmp_path_factory.mktemp("tls_server")
    extra = (f"tls: {{cert: {certs / 'server.pem'}, key: {certs / 'server.key'}, client_ca: {certs / 'ca.pem'}, "
             f"require_client_cert: true}}\nexperiments: [{REPO / 'tests' / 'data' / 'sim_experiments'}]\n"
             f"outcomes_db: {d / 'o.db'}\n")
    s = Server(write_config(d, [str(REPO / "config" / "policies" / "gab.yaml")],
                            model_repository=REPO / "config" / "models", extra=extra))
    yield s
    assert s.stop() == 0, s.output()


def tls_args(certs):
    return ["--ca", str(certs / "ca.pem"), "--cert", str(certs / "client.pem"), "--key", str(certs / "client.key")]


def run(binary, *args):
    return subprocess.run([str(require_binary(binary)), *args], capture_output=True, text=True, timeout=300)


def test_the_python_client_connects_by_address_and_with_a_server_name(server, certs):
    from omnid_client import PolicyClient
    kw = dict(ca=str(certs / "ca.pem"), cert=str(certs / "client.pem"), key=str(certs / "client.key"))
    obs = [dict(proprio=np.zeros(4, np.float32))] * 2
    c = PolicyClient(server.address, **kw)
    assert c.health() == "SERVING" and c.predict("gab", obs, seed=1).actions.shape[1] == 4
    c.close()
    # Dialing a name the certificate lacks ("omnid.internal" resolves nowhere: dial the IP and
    # check the certificate as the name it carries).
    port = server.address.rsplit(":", 1)[1]
    c = PolicyClient(f"127.0.0.1:{port}", server_name="localhost", **kw)
    assert c.health() == "SERVING"
    c.close()


def test_omnid_cli_every_command(server, certs):
    base = ["--server", server.address, *tls_args(certs)]
    assert run("omnid-cli", *base, "health").stdout.strip() == "SERVING"
    assert "gab" in run("omnid-cli", *base, "list").stdout.split()
    assert json.loads(run("omnid-cli", *base, "describe", "gab").stdout)["name"] == "gab"
    p = run("omnid-cli", *base, "predict", "gab", "--proprio", "0,0,0,0", "--seed", "1")
    assert p.returncode == 0 and len(json.loads(p.stdout)["actions"]) > 0, p.stderr
    p = run("omnid-cli", *base, "--server-name", "localhost", "health")
    assert p.stdout.strip() == "SERVING", p.stderr


def test_omnid_sim_every_subcommand_that_talks_to_a_server(server, certs, tmp_path):
    common = ["--task", "lift", "--quiet", "--server", server.address, *tls_args(certs)]
    p = run("omnid-sim", "rollout", *common, "--policy", "gab", "--episodes", "1", "--json", str(tmp_path / "r.json"))
    assert p.returncode == 0, p.stderr
    p = run("omnid-sim", "sweep", *common, "--policy", "gab", "--experts", "ga,gb", "--grid", "0.5", "--episodes", "1",
            "--csv", str(tmp_path / "s.csv"), "--png", str(tmp_path / "s.png"))
    assert p.returncode == 0, p.stderr
    p = run("omnid-sim", "ab", *common, "--experiment", "gab_ab", "--robots", "1", "--episodes", "2",
            "--png", str(tmp_path / "ab.png"))
    assert p.returncode == 0, p.stderr


def test_omnid_bench_drives_a_tls_server(server, certs, tmp_path):
    p = run("omnid-bench", "--server", server.address, *tls_args(certs), "--policy", "gab", "--systems", "omnid",
            "--encodings", "raw", "--robots", "1", "--duration", "1", "--warmup", "0.2", "--frames", "2", "--seeds", "1")
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout)["results"][0]["chunks"] > 0


def test_a_plaintext_client_is_told_the_server_may_want_tls(server):
    p = run("omnid-cli", "--server", server.address, "--timeout", "3", "health")
    assert p.returncode == 1 and "pass --ca CA.pem" in p.stderr
    p = run("omnid-sim", "rollout", "--task", "lift", "--episodes", "1", "--server", server.address, "--policy", "gab")
    assert p.returncode == 2 and "a server with TLS refuses a plaintext client" in p.stderr
