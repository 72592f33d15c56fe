"""TLS / mTLS, scoped bearer tokens and hot reload against the real omnid-server binary.

Certificates are made here with openssl (a CA, a server certificate for 127.0.0.1 and localhost,
a client certificate); tokens are stored hashed (SHA-256) in a tokens file the server rereads when
it changes."""
from __future__ import annotations

import hashlib
import shutil
import signal
import subprocess
import threading
import time

import numpy as np
import pytest

from omnid_testing import BIN, DATA, Server, require_binary, write_config

grpc = pytest.importorskip("grpc")


def openssl(*args, cwd):
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True)


@pytest.fixture(scope="module")
def certs(tmp_path_factory):
    if shutil.which("openssl") is None:
        pytest.skip("openssl not installed")
    d = tmp_path_factory.mktemp("certs")
    openssl("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "2", "-subj", "/CN=omnid-test-ca",
            "-keyout", "ca.key", "-out", "ca.pem", cwd=d)
    (d / "san.cnf").write_text("subjectAltName=IP:127.0.0.1,DNS:localhost\n")
    for name in ("server", "client", "stranger"):
        openssl("req", "-newkey", "rsa:2048", "-nodes", "-subj", f"/CN={name}", "-keyout", f"{name}.key",
                "-out", f"{name}.csr", cwd=d)
    for name in ("server", "client"):
        openssl("x509", "-req", "-in", f"{name}.csr", "-CA", "ca.pem", "-CAkey", "ca.key", "-CAcreateserial",
                "-days", "2", "-extfile", "san.cnf", "-out", f"{name}.pem", cwd=d)
    # A client certificate no trusted CA signed.
    openssl("x509", "-req", "-in", "stranger.csr", "-signkey", "stranger.key", "-days", "2", "-out",
            "stranger.pem", cwd=d)
    return d


def state_obs():
    return [dict(proprio=np.zeros(4, np.float32))] * 2


@pytest.fixture(scope="module")
def tls_server(certs, tmp_path_factory):
    extra = (f"tls: {{cert: {certs / 'server.pem'}, key: {certs / 'server.key'}, "
             f"client_ca: {certs / 'ca.pem'}, require_client_cert: true}}\n")
    s = Server(write_config(tmp_path_factory.mktemp("tls"), ["gab.yaml"], extra=extra))
    yield s
    assert s.stop() == 0, s.output()


def test_mtls_client_with_a_signed_certificate_is_served(tls_server, certs):
    from omnid_client import PolicyClient
    c = PolicyClient(tls_server.address, ca=str(certs / "ca.pem"), cert=str(certs / "client.pem"),
                     key=str(certs / "client.key"))
    assert c.health() == "SERVING"
    assert c.predict("gab", state_obs(), seed=1).actions.shape == (8, 2)
    c.close()


@pytest.mark.parametrize("who", ["plaintext", "no_client_cert", "untrusted_client_cert"])
def test_clients_without_a_trusted_certificate_are_refused(tls_server, certs, who):
    from omnid_client import PolicyClient
    kw = {}
    if who != "plaintext":
        kw["ca"] = str(certs / "ca.pem")
    if who == "untrusted_client_cert":
        kw.update(cert=str(certs / "stranger.pem"), key=str(certs / "stranger.key"))
    c = PolicyClient(tls_server.address, timeout=3, **kw)
    with pytest.raises(grpc.RpcError) as e:
        c.health()
    assert e.value.code() == grpc.StatusCode.UNAVAILABLE
    c.close()


def test_cpp_clients_take_the_ca_and_client_certificate(tls_server, certs):
    cli = require_binary("omnid-cli")
    base = [str(cli), "--server", tls_server.address, "--ca", str(certs / "ca.pem"), "--cert",
            str(certs / "client.pem"), "--key", str(certs / "client.key")]
    assert subprocess.run(base + ["health"], capture_output=True, text=True, timeout=30).stdout.strip() == "SERVING"
    p = subprocess.run(base + ["predict", "gab", "--proprio", "0,0,0,0", "--seed", "1"], capture_output=True,
                       text=True, timeout=30)
    assert p.returncode == 0, p.stderr


# --- tokens ----------------------------------------------------------------------------------

def token_line(name, secret, scopes, prefix=None):
    h = hashlib.sha256(secret.encode()).hexdigest()
    line = f"  - {{name: {name}, sha256: {h}, scopes: [{', '.join(scopes)}]"
    return line + (f", robot_prefix: \"{prefix}\"}}\n" if prefix else "}\n")


@pytest.fixture(scope="module")
def token_server(tmp_path_factory):
    d = tmp_path_factory.mktemp("tokens")
    tokens = d / "tokens.yaml"
    tokens.write_text("tokens:\n" + token_line("robots", "s3cret-robots", ["predict"], "lab-a-")
                      + token_line("ops", "s3cret-ops", ["admin"]))
    s = Server(write_config(d, ["gab.yaml"], extra=f"auth: {{tokens: {tokens}}}\n"))
    s.tokens = tokens
    yield s
    assert s.stop() == 0, s.output()


def client_with(server, token):
    from omnid_client import PolicyClient
    return PolicyClient(server.address, token=token)


def test_a_robot_prefixed_token_lists_and_describes_and_omnid_cli_predicts_with_it(token_server):
    """The predict scope covers listing and describing, which name no robot; a prefixed token
    used to get PERMISSION_DENIED "may act only for robots 'lab-a-*', not ''" there, so
    omnid-cli predict (which describes first) always failed with it."""
    robots = client_with(token_server, "s3cret-robots")
    assert robots.list_policies() == ["gab"]
    assert robots.describe("gab")["action_dim"] == 2
    cli = [str(require_binary("omnid-cli")), "--server", token_server.address, "--token", "s3cret-robots"]
    p = subprocess.run(cli + ["predict", "gab", "--proprio", "0,0,0,0", "--robot", "lab-a-1", "--seed", "1"],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    p = subprocess.run(cli + ["predict", "gab", "--proprio", "0,0,0,0", "--robot", "lab-b-1"],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode != 0 and "PERMISSION_DENIED" in p.stderr


def test_calls_need_a_token_with_the_scope_and_robot_prefix(token_server):
    none, robots, ops = (client_with(token_server, t) for t in ("", "s3cret-robots", "s3cret-ops"))
    assert none.health() == "SERVING"  # health stays open
    with pytest.raises(grpc.RpcError) as e:
        none.predict("gab", state_obs())
    assert e.value.code() == grpc.StatusCode.UNAUTHENTICATED
    with pytest.raises(grpc.RpcError) as e:
        client_with(token_server, "guessed").predict("gab", state_obs())
    assert e.value.code() == grpc.StatusCode.UNAUTHENTICATED and "unknown token" in e.value.details()
    assert robots.predict("gab", state_obs(), robot_id="lab-a-7").actions.shape == (8, 2)
    with pytest.raises(grpc.RpcError) as e:
        robots.predict("gab", state_obs(), robot_id="lab-b-1")
    assert e.value.code() == grpc.StatusCode.PERMISSION_DENIED and "lab-a-*" in e.value.details()
    with pytest.raises(grpc.RpcError) as e:
        robots.reload()
    assert e.value.code() == grpc.StatusCode.PERMISSION_DENIED and "'admin' scope" in e.value.details()
    with robots.session("gab", robot_id="lab-b-2") as s, pytest.raises(grpc.RpcError) as e:
        s.predict(state_obs()[0])
    assert e.value.code() == grpc.StatusCode.PERMISSION_DENIED
    assert ops.reload() >= 2  # admin may do everything
    assert ops.predict("gab", state_obs()).actions.shape == (8, 2)


def test_the_tokens_file_is_reread_when_it_changes(token_server):
    newcomer = client_with(token_server, "s3cret-new")
    with pytest.raises(grpc.RpcError):
        newcomer.list_policies()
    text = token_server.tokens.read_text()
    token_server.tokens.write_text(text + token_line("new", "s3cret-new", ["predict"]))
    deadline = time.time() + 10
    while True:
        try:
            assert newcomer.list_policies() == ["gab"]
            break
        except grpc.RpcError:
            assert time.time() < deadline, "the new token was not picked up"
            time.sleep(0.3)
    token_server.tokens.write_text("tokens: [not, valid")  # a broken file keeps the old table
    time.sleep(1.5)
    assert newcomer.list_policies() == ["gab"]
    token_server.tokens.write_text(text + token_line("new", "s3cret-new", ["predict"]))


# --- hot reload ------------------------------------------------------------------------------

def test_reload_under_load_swaps_sets_with_zero_failed_calls(tmp_path):
    """16 robots stream requests while the configuration is reloaded five times (SIGHUP and the
    admin RPC), once to a set that fails to load: no call fails, the broken set is refused with
    its reason, and the generation counts the successful reloads."""
    from omnid_client import PolicyClient
    pol = tmp_path / "policies"
    pol.mkdir()
    (pol / "gab.yaml").write_text((DATA / "policies" / "gab.yaml").read_text())
    cfg = write_config(tmp_path, [str(pol)])
    server = Server(cfg)
    stop = threading.Event()
    failures, calls = [], [0]
    lock = threading.Lock()

    def robot(i):
        c = PolicyClient(server.address)
        with c.session("gab", robot_id=f"r{i}", episode_id="e") as s:
            k = 0
            while not stop.is_set():
                try:
                    s.predict(dict(proprio=np.full(4, 0.01 * k, np.float32)), seed=k)
                    with lock:
                        calls[0] += 1
                except grpc.RpcError as e:
                    with lock:
                        failures.append(f"{e.code()}: {e.details()}")
                k += 1
        c.close()

    threads = [threading.Thread(target=robot, args=(i,)) for i in range(16)]
    for t in threads:
        t.start()
    admin = PolicyClient(server.address)
    try:
        time.sleep(1.0)
        assert admin.reload() == 2
        server.proc.send_signal(signal.SIGHUP)
        time.sleep(1.0)
        (pol / "broken.yaml").write_text("name: broken\nexperts: [no_such_expert]\n")
        with pytest.raises(grpc.RpcError) as e:
            admin.reload()
        assert "no_such_expert" in e.value.details()
        (pol / "broken.yaml").unlink()
        assert admin.reload() == 4
        (pol / "gab2.yaml").write_text((DATA / "policies" / "gab.yaml").read_text().replace("name: gab", "name: gab2"))
        assert admin.reload() == 5
        assert sorted(admin.list_policies()) == ["gab", "gab2"]
        time.sleep(1.0)
    finally:
        stop.set()
        for t in threads:
            t.join(timeout=30)
    assert failures == [], failures[:5]
    assert calls[0] > 100
    assert server.metric("omnid_config_generation") == 5
    assert server.metric("omnid_config_reloads_total", result="failed") == 1
    # Each reload is logged with who asked and the generation serving after it.
    assert "reloaded (asked by the Reload RPC from ipv4:127.0.0.1:" in server.output()
    assert "), generation 3" in server.output()
    admin.close()
    assert server.stop() == 0
