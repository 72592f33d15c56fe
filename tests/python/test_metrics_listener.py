"""The metrics port (server/http) survives any HTTP request: unknown paths, '/', every method,
long targets and headers, half-closed and silent connections, garbage, a thousand at once; gRPC
keeps serving throughout. A plain GET / used to kill the server (docs/hardening.md)."""
from __future__ import annotations

import socket
import threading

import numpy as np
import pytest

from omnid_testing import Server, write_config


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    s = Server(write_config(tmp_path_factory.mktemp("listener"), ["gab.yaml"]))
    yield s
    assert s.stop() == 0, s.output()


def exchange(port: int, data: bytes, half_close: bool = False, timeout: float = 10.0) -> bytes:
    """Sends `data`, optionally half-closes, and reads the answer until the server closes."""
    with socket.create_connection(("127.0.0.1", port), timeout=timeout) as s:
        if data:
            s.sendall(data)
        if half_close:
            s.shutdown(socket.SHUT_WR)
        out = b""
        while True:
            try:
                chunk = s.recv(65536)
            except (ConnectionResetError, socket.timeout):
                break
            if not chunk:
                break
            out += chunk
        return out


def status(answer: bytes) -> int:
    return int(answer.split(b" ", 2)[1]) if answer.startswith(b"HTTP/1.1 ") else -1


def still_serving(server) -> None:
    c = server.client()
    try:
        r = c.predict("gab", [dict(proprio=np.zeros(4, np.float32))] * 2, seed=3)
        assert r.actions.shape[0] > 0
    finally:
        c.close()
    assert server.proc.poll() is None, server.output()


def get(path: str, method: str = "GET", headers: str = "") -> bytes:
    return f"{method} {path} HTTP/1.1\r\nHost: x\r\n{headers}\r\n".encode()


def test_root_and_unknown_paths_are_answered_and_the_server_lives(server):
    assert status(exchange(server.metrics_port, get("/"))) == 302  # to /status
    for path in ["/nope", "/metrics/x", "/%2e%2e/etc/passwd", "/" + "a" * 3000, "/?q=%zz",
                 "/experiments/%3Cscript%3E", "/experiments/"]:
        answer = exchange(server.metrics_port, get(path))
        assert status(answer) in (400, 404), (path, answer[:200])
    assert b"omnid_policies_loaded 1" in exchange(server.metrics_port, get("/metrics"))
    still_serving(server)


@pytest.mark.parametrize("method", ["POST", "PUT", "DELETE", "OPTIONS", "PATCH", "TRACE", "CONNECT", "BREW"])
def test_every_method_but_get_and_head_is_405(server, method):
    answer = exchange(server.metrics_port, get("/metrics", method, "Content-Length: 0\r\n"))
    assert status(answer) == 405 and b"Allow: GET, HEAD" in answer, answer[:200]


def test_head_has_no_body(server):
    answer = exchange(server.metrics_port, get("/metrics", "HEAD"))
    assert status(answer) == 200 and answer.endswith(b"\r\n\r\n")


@pytest.mark.parametrize("data,code", [
    (b"GET / HTTP/1.1\r\nHost: x\r\n" + b"X-Long: " + b"v" * 20000 + b"\r\n\r\n", 431),
    (b"GET /" + b"p" * 5000 + b" HTTP/1.1\r\n\r\n", 414),
    (b"".join(b"X-H%d: v\r\n" % i for i in range(100)).join([b"GET / HTTP/1.1\r\n", b"\r\n"]), 431),
    (b"GET / HTTP/2.0\r\n\r\n", 505),
    (b"GET / SPDY\r\n\r\n", 400),
    (b"\x16\x03\x01\x02\x00\x01\x00\x01\xfc\x03\x03\r\n\r\n", 400),   # a TLS hello, then a blank line
    (b"GET  /  HTTP/1.1\r\n\r\n", 400),
    (b"GET noslash HTTP/1.1\r\n\r\n", 400),
    (b"GET / HTTP/1.1\r\nNoColon\r\n\r\n", 400),
    (b"GET / HTTP/1.1\r\nContent-Length: x\r\n\r\n", 400),
    (b"GET / HTTP/1.1\r\nContent-Length: 999999999\r\n\r\n", 413),
    (b"GET / HTTP/1.1\r\nTransfer-Encoding: chunked\r\n\r\n", 501),
    (b"GET / HTTP/1.1\r\nBad\x01Header: v\r\n\r\n", 400),
])
def test_malformed_heads_get_a_status_and_the_server_lives(server, data, code):
    assert status(exchange(server.metrics_port, data)) == code


def test_half_closed_silent_and_truncated_connections_leave_it_serving(server):
    assert exchange(server.metrics_port, b"GET /metr", half_close=True) == b""
    assert exchange(server.metrics_port, b"", half_close=True) == b""
    silent = [socket.create_connection(("127.0.0.1", server.metrics_port)) for _ in range(20)]
    assert status(exchange(server.metrics_port, get("/metrics"))) == 200  # while 20 clients idle
    for s in silent:
        s.close()
    still_serving(server)


def test_a_thousand_requests_at_once(server):
    codes = []
    lock = threading.Lock()

    def one(i):
        try:
            code = status(exchange(server.metrics_port, get("/metrics" if i % 2 else "/x%d" % i), timeout=30))
        except OSError:
            code = -2   # refused at the backlog: allowed, a crash is not
        with lock:
            codes.append(code)

    threads = [threading.Thread(target=one, args=(i,)) for i in range(1000)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(codes) == 1000
    assert all(c in (200, 404, 503, -2) for c in codes), sorted(set(codes))
    assert codes.count(200) + codes.count(404) > 500, sorted(set(codes))
    still_serving(server)
    assert status(exchange(server.metrics_port, get("/metrics"))) == 200
