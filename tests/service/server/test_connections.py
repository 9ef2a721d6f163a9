"""Connection limits and strict bodies: read timeout, header size, concurrency, UTF-8 only, and
the detection cap checked before the schema validates every detection."""

from __future__ import annotations

import json
import socket
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator
from functools import partial
from pathlib import Path
from typing import Any

import httpx
import pydantic
import pytest
from fastapi.testclient import TestClient

from service.main import create_app
from service.middleware import ServiceMiddleware
from service.server import (
    BACKSTOP_S,
    ConnectionPool,
    GuardedHttpToolsProtocol,
    refuse_new_handshakes,
    uvicorn_config,
)
from service.settings import Settings
from tests.live_server import live_server
from tests.service.helpers import frame_json, random_sequence

FRAME = frame_json(random_sequence(9, 1)[0])
PROBLEM = "application/problem+json"


# --------------------------------------------------------------------------- settings -> uvicorn
def test_the_serve_command_hands_the_limits_to_uvicorn(make_settings) -> None:
    settings = make_settings(
        keep_alive_s=3,
        read_timeout_s=4.5,
        max_header_bytes=4096,
        limit_concurrency=77,
        max_connections=300,
        shutdown_grace_s=12,
        shutdown_lame_duck_s=2,
        retry_after_s=5,
    )
    app = create_app(settings)
    config = uvicorn_config(app, settings)
    assert config.timeout_keep_alive == 3
    # Requests in flight are the app's (ServiceMiddleware): uvicorn's own limit would
    # count open connections too.
    assert config.limit_concurrency is None
    limiter = next(m for m in app.user_middleware if m.cls is ServiceMiddleware)
    assert limiter.kwargs["limit"] == 77 and limiter.kwargs["retry_after_s"] == 5
    assert config.timeout_lame_duck == 0  # DrainingServer runs its own, then closes the listener
    assert config.timeout_graceful_shutdown == 12 - 2 + BACKSTOP_S
    assert config.ws == "none"
    assert issubclass(config.http, GuardedHttpToolsProtocol)
    limits = config.http.limits
    assert (limits.read_timeout_s, limits.max_header_bytes, limits.max_connections) == (
        4.5, 4096, 300
    )  # fmt: skip
    assert config.http.pool.max_connections == 300


def test_the_defaults_are_safe() -> None:
    s = Settings()
    assert (s.keep_alive_s, s.read_timeout_s, s.max_header_bytes) == (75, 10.0, 16_384)
    assert (s.limit_concurrency, s.max_connections) == (1024, 4096)
    assert (s.shutdown_grace_s, s.shutdown_lame_duck_s) == (30.0, 5)


def test_the_lame_duck_must_fit_in_the_grace() -> None:
    with pytest.raises(pydantic.ValidationError, match="shorter than the grace"):
        Settings(shutdown_grace_s=2, shutdown_lame_duck_s=2)


def test_connections_must_outnumber_the_requests_in_flight() -> None:
    with pytest.raises(pydantic.ValidationError, match="above CURVE_LIMIT_CONCURRENCY"):
        Settings(limit_concurrency=100, max_connections=100)
    assert Settings(limit_concurrency=0, max_connections=16).max_connections == 16


# --------------------------------------------------------------------------- strict JSON
@pytest.mark.parametrize("encoding", ["utf-16", "utf-16-le", "utf-16-be", "utf-32", "utf-32-le"])
def test_a_body_that_is_not_utf8_is_400(client: TestClient, encoding: str) -> None:
    raw = json.dumps(FRAME).encode(encoding)
    assert json.loads(raw) == FRAME  # what Python's own parser would have accepted
    response = client.post(
        "/v1/sessions/u/frames", content=raw, headers={"content-type": "application/json"}
    )
    assert response.status_code == 400
    assert response.headers["content-type"] == PROBLEM
    assert response.json()["type"] == "urn:curve:problem:bad-request"
    assert "UTF-8" in response.json()["detail"]
    assert client.get("/v1/sessions/u").status_code == 404


def test_invalid_utf8_is_400_and_utf8_beyond_ascii_is_fine(client: TestClient) -> None:
    body = json.dumps({**FRAME, "note": "café"}, ensure_ascii=False).encode()  # ignored field
    headers = {"content-type": "application/json"}
    assert client.post("/v1/sessions/u/frames", content=body, headers=headers).status_code == 200
    broken = body.replace("é".encode(), b"\xe9")  # latin-1 byte: not UTF-8
    refused = client.post("/v1/predict", content=broken, headers=headers)
    assert refused.status_code == 400 and refused.json()["type"] == "urn:curve:problem:bad-request"


# --------------------------------------------------------------------------- detection cap
def crowded(n: int, bad_last: bool = True) -> dict[str, Any]:
    """A frame of ``n`` detections; the last one's category is invalid when ``bad_last``."""
    det = {"category": "car", "bbox": [1.0, 2.0, 30.0, 40.0]}
    dets = [det] * (n - 1) + [{**det, "category": "truck" if bad_last else "car"}]
    return {**FRAME, "detections": dets}


def test_the_detection_cap_is_checked_before_the_schema(make_client) -> None:
    client = make_client(max_detections=8)
    # The last detection is invalid too; the cap answers first, so no detection was validated.
    for path, body in (
        ("/v1/sessions/c/frames", crowded(12_000)),
        ("/v1/predict", {"frames": [FRAME, {**crowded(12_000), "frame_index": 1}]}),
    ):
        response = client.post(path, json=body)
        assert response.status_code == 422, path
        assert "12000 detections; at most 8" in response.json()["detail"], path
    at_cap = client.post("/v1/sessions/c/frames", json=crowded(8, bad_last=False))
    assert at_cap.status_code == 200
    # Under the cap the schema still has its say.
    invalid = client.post("/v1/sessions/c/frames", json={**crowded(3), "frame_index": 5})
    assert invalid.status_code == 422
    assert invalid.json()["errors"][0]["type"] == "literal_error"


# --------------------------------------------------------------------------- a real server
READ_TIMEOUT_S = 1.5
LIMIT = 4


@pytest.fixture(scope="module")
def server(checkpoint_path: Path) -> Iterator[tuple[str, int]]:
    env = {
        "CURVE_READ_TIMEOUT_S": str(READ_TIMEOUT_S),
        "CURVE_MAX_HEADER_BYTES": "2048",
        "CURVE_LIMIT_CONCURRENCY": str(LIMIT),
        "CURVE_KEEP_ALIVE_S": "1",
        "CURVE_SHUTDOWN_LAME_DUCK_S": "0",
    }
    with live_server(checkpoint_path, **env) as url:
        yield url, int(url.rsplit(":", 1)[1])


def connect(port: int) -> socket.socket:
    return socket.create_connection(("127.0.0.1", port), timeout=10)


def read_response(sock: socket.socket) -> tuple[int, dict[str, str], bytes]:
    data = b""
    while b"\r\n\r\n" not in data:
        chunk = sock.recv(65536)
        assert chunk, f"connection closed before a response: {data!r}"
        data += chunk
    head, body = data.split(b"\r\n\r\n", 1)
    lines = head.decode("latin-1").split("\r\n")
    headers = dict(line.split(": ", 1) for line in lines[1:])
    headers = {k.lower(): v for k, v in headers.items()}
    while len(body) < int(headers.get("content-length", 0)):
        body += sock.recv(65536)
    return int(lines[0].split()[1]), headers, body


def closed_after(sock: socket.socket) -> float:
    """Seconds until the server closes ``sock`` (reading and dropping what it sends)."""
    started = time.monotonic()
    while sock.recv(65536):
        pass
    return time.monotonic() - started


def get(path: str) -> bytes:
    return f"GET {path} HTTP/1.1\r\nHost: test\r\n\r\n".encode()


@pytest.mark.slow
def test_a_silent_connection_is_closed_after_the_read_timeout(server: tuple[str, int]) -> None:
    with connect(server[1]) as sock:
        assert READ_TIMEOUT_S - 0.2 < closed_after(sock) < READ_TIMEOUT_S + 3


@pytest.mark.slow
def test_a_request_trickled_byte_by_byte_is_closed_after_the_read_timeout(
    server: tuple[str, int],
) -> None:
    request = get("/health/live")
    with connect(server[1]) as sock:
        started, closed = time.monotonic(), False
        for byte in request[:-2]:  # never the final CRLF
            try:
                sock.sendall(bytes([byte]))
            except OSError:  # the server has closed it
                closed = True
                break
            if time.monotonic() - started > READ_TIMEOUT_S + 3:
                break
            time.sleep(0.05)
        if not closed:
            assert closed_after(sock) < 1
        assert time.monotonic() - started < READ_TIMEOUT_S + 3


@pytest.mark.slow
def test_an_idle_keep_alive_connection_is_closed(server: tuple[str, int]) -> None:
    with connect(server[1]) as sock:
        sock.sendall(get("/health/live"))
        assert read_response(sock)[0] == 200
        assert closed_after(sock) < 3  # CURVE_KEEP_ALIVE_S=1


@pytest.mark.slow
@pytest.mark.parametrize("complete", [True, False], ids=["complete", "unterminated"])
def test_headers_over_the_limit_get_431(server: tuple[str, int], complete: bool) -> None:
    request = b"GET /health/live HTTP/1.1\r\nHost: test\r\nX-Pad: " + b"a" * 4000 + b"\r\n"
    with connect(server[1]) as sock:
        sock.sendall(request + (b"\r\n" if complete else b""))
        status, headers, body = read_response(sock)
        assert status == 431 and headers["content-type"] == PROBLEM
        assert json.loads(body)["type"] == "urn:curve:problem:headers-too-large"
        assert closed_after(sock) < 1


def post_head(*headers: str) -> bytes:
    lines = ["POST /v1/predict HTTP/1.1", "Host: test", "Content-Type: application/json", *headers]
    return ("\r\n".join(lines) + "\r\n\r\n").encode()


# Requests the HTTP parser refuses, each as a client sends it in full.
MALFORMED = {
    "Content-Length and Transfer-Encoding": post_head(
        "Content-Length: 5", "Transfer-Encoding: chunked"
    )
    + b"0\r\n\r\n",
    "two Content-Lengths": post_head("Content-Length: 5", "Content-Length: 6") + b"hello!",
    "Content-Length -1": post_head("Content-Length: -1"),
    "Content-Length +2": post_head("Content-Length: +2") + b"{}",
    "Content-Length 1e3": post_head("Content-Length: 1e3"),
    "Content-Length 10^23": post_head("Content-Length: 1" + "0" * 23),
    "Content-Length shorter than the body": post_head("Content-Length: 2") + b"{}trailing junk",
    "a negative chunk size": post_head("Transfer-Encoding: chunked") + b"-5\r\nhello\r\n0\r\n\r\n",
    "a 20-hex-digit chunk size": post_head("Transfer-Encoding: chunked")
    + b"F" * 20
    + b"\r\nhello\r\n0\r\n\r\n",
    "the HTTP/2 preface": b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n",
    "method FOO": b"FOO / HTTP/1.1\r\nHost: test\r\n\r\n",
    "method BREW": b"BREW /pot HTTP/1.1\r\nHost: test\r\n\r\n",
    "HTTP/9.9": b"GET /health/live HTTP/9.9\r\nHost: test\r\n\r\n",
    "a bare LF": b"GET /health/live HTTP/1.1\nHost: test\n\n",
    "a non-ASCII target": "GET /v1/caf\u00e9 HTTP/1.1\r\nHost: test\r\n\r\n".encode("latin-1"),
}


@pytest.mark.slow
@pytest.mark.parametrize("case", list(MALFORMED))
def test_a_request_the_parser_refuses_gets_a_problem_and_a_clean_close(
    server: tuple[str, int], case: str
) -> None:
    with connect(server[1]) as sock:
        sock.sendall(MALFORMED[case])
        status, headers, body = read_response(sock)
        assert status == 400 and headers["content-type"] == PROBLEM, body
        assert json.loads(body)["type"] == "urn:curve:problem:bad-request"
        assert headers["connection"] == "close"
        assert closed_after(sock) < 1  # a FIN, not a reset: recv() raised nothing


@pytest.mark.slow
@pytest.mark.parametrize("upgrade", ["websocket", "h2c"])
def test_an_upgrade_request_is_answered_as_http_then_closed(
    server: tuple[str, int], upgrade: str
) -> None:
    with connect(server[1]) as sock:
        sock.sendall(
            b"GET /health/live HTTP/1.1\r\nHost: test\r\nConnection: Upgrade\r\n"
            b"Upgrade: " + upgrade.encode() + b"\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"
            b"Sec-WebSocket-Version: 13\r\n\r\n"
        )
        status, headers, _ = read_response(sock)
        assert status == 200 and headers["connection"] == "close"
        assert closed_after(sock) < 1


@pytest.mark.slow
def test_a_413_reaches_a_client_still_sending_its_body(server: tuple[str, int]) -> None:
    """The answer comes before the 20 MB body is read; the server reads and drops the rest
    rather than resetting the connection (which would lose the 413 to a client like httpx,
    which sends the whole body before it reads)."""
    body = b'{"pad": "' + b"x" * 20_000_000 + b'"}'
    response = httpx.post(
        f"{server[0]}/v1/sessions/big/frames",
        content=body,
        headers={"content-type": "application/json"},
        timeout=30,
    )
    assert response.status_code == 413
    assert response.json()["type"] == "urn:curve:problem:payload-too-large"


def start_predict(port: int) -> socket.socket:
    """A predict whose headers are in and whose body is not: a request in flight."""
    sock = connect(port)
    sock.sendall(
        b"POST /v1/predict HTTP/1.1\r\nHost: test\r\nContent-Type: application/json\r\n"
        b"Content-Length: 100\r\n\r\n{"
    )
    return sock


@pytest.mark.slow
def test_over_the_concurrency_limit_a_request_gets_a_problem_but_liveness_answers(
    server: tuple[str, int],
) -> None:
    port = server[1]
    idle = [connect(port) for _ in range(2 * LIMIT)]  # open connections do not count
    with connect(port) as sock:
        sock.sendall(get("/health/ready"))
        assert read_response(sock)[0] == 200
    held = [start_predict(port) for _ in range(LIMIT)]
    time.sleep(0.3)  # the server reads their headers: LIMIT requests in flight
    try:
        with connect(port) as sock:
            body = json.dumps(FRAME).encode()
            sock.sendall(
                b"POST /v1/sessions/busy/frames HTTP/1.1\r\nHost: test\r\n"
                b"Content-Type: application/json\r\nContent-Length: "
                + str(len(body)).encode()
                + b"\r\n\r\n"
                + body
            )
            status, headers, payload = read_response(sock)
            assert status == 503 and headers["content-type"] == PROBLEM
            assert json.loads(payload)["type"] == "urn:curve:problem:concurrency-limit"
            assert "retry-after" in headers
            sock.sendall(get("/health/live"))  # the same connection, kept: a busy process is
            assert read_response(sock)[0] == 200  # alive, no restart for it
    finally:
        for sock in held + idle:
            sock.close()
    time.sleep(0.2)  # the server sees them go
    with connect(port) as sock:
        sock.sendall(get("/v1/sessions/busy"))
        assert read_response(sock)[0] == 404  # the refused frame created nothing
    with connect(port) as sock:  # counted, though no route saw it
        sock.sendall(get("/metrics"))
        metrics = read_response(sock)[2].decode()
    assert 'curve_requests_rejected_total{reason="concurrency_limit"} 1.0' in metrics


# --------------------------------------------------------------------------- idle connections
def open_idle(port: int, n: int) -> list[socket.socket]:
    """``n`` connections that never send a byte."""
    return [connect(port) for _ in range(n)]


def closed_by_server(socks: list[socket.socket]) -> int:
    """How many of ``socks`` the server has closed (EOF or reset waiting to be read)."""
    closed = 0
    for sock in socks:
        sock.setblocking(False)
        try:
            closed += sock.recv(1) == b""
        except BlockingIOError:
            pass
        except ConnectionError:
            closed += 1
    return closed


class KeyHolder(threading.Thread):
    """A tenant's client (keep-alive) and a readiness probe (a new connection each time),
    asking until stopped; every status they got."""

    def __init__(self, url: str) -> None:
        super().__init__(daemon=True)
        self.url, self.statuses, self.stop = url, Counter[str](), threading.Event()

    def _count(self, name: str, call: Callable[[], httpx.Response]) -> None:
        try:
            self.statuses[f"{name} {call().status_code}"] += 1
        except httpx.HTTPError as exc:
            self.statuses[f"{name} {type(exc).__name__}"] += 1

    @property
    def rounds(self) -> int:
        return self.statuses.total() // 3

    def wait_rounds(self, n: int, timeout_s: float = 30) -> None:
        """Return once ``n`` more rounds of the three requests are done."""
        target, deadline = self.rounds + n, time.monotonic() + timeout_s
        while self.rounds < target:
            assert time.monotonic() < deadline, f"the key holder is stuck: {self.statuses}"
            time.sleep(0.02)

    def run(self) -> None:
        key = {"X-API-Key": "k-flood"}
        with httpx.Client(base_url=self.url, headers=key, timeout=5) as client:
            index = 0
            while not self.stop.is_set():
                frame = {**FRAME, "frame_index": index}
                self._count("model", partial(client.get, "/v1/model"))
                self._count("frame", partial(client.post, "/v1/sessions/f/frames", json=frame))
                self._count("ready", partial(httpx.get, f"{self.url}/health/ready", timeout=5))
                index += 1


@pytest.fixture(scope="module")
def defaults(checkpoint_path: Path) -> Iterator[str]:
    """A server with the default connection limits (a key set; no read timeout in the way)."""
    env = {"CURVE_API_KEYS": "k-flood", "CURVE_READ_TIMEOUT_S": "60"}
    with live_server(checkpoint_path, **env) as url:
        yield url


@pytest.mark.slow
def test_idle_connections_cannot_lock_out_a_key_holder_or_readiness(defaults: str) -> None:
    """1,500 silent connections (no key needed to open one), with the default limits: none of
    them counts as a request in flight. Then 3,000 more, past CURVE_MAX_CONNECTIONS (4096): the
    longest-waiting are closed, and the client that keeps asking is never one of them."""
    port = int(defaults.rsplit(":", 1)[1])
    holder = KeyHolder(defaults)
    holder.start()
    idle: list[socket.socket] = []
    try:
        holder.wait_rounds(2)
        idle += open_idle(port, 1500)
        holder.wait_rounds(5)  # the flood held open meanwhile
        assert closed_by_server(idle) == 0  # within the bound: nothing closed
        idle += open_idle(port, 3000)
        holder.wait_rounds(5)
        evicted = closed_by_server(idle)
    finally:
        holder.stop.set()
        holder.join(10)
        for sock in idle:
            sock.close()
    metrics = httpx.get(f"{defaults}/metrics", timeout=5).text
    assert set(holder.statuses) == {"model 200", "frame 200", "ready 200"}, holder.statuses
    assert 4500 - 4096 <= evicted <= 4500 - 4096 + 50, evicted  # the flood's oldest, no more
    assert f"curve_connections_evicted_total {float(evicted)}" in metrics


@pytest.mark.slow
def test_a_connection_idle_past_the_clients_expiry_is_still_the_servers(defaults: str) -> None:
    """The client library (httpx, as curve_client uses it) drops an idle connection after 5 s;
    the server keeps one 75 s, so it is never the server that closes a connection a client may
    still send on (the race in which a request gets no answer)."""
    client_expiry = httpx.Limits().keepalive_expiry
    assert client_expiry is not None and Settings().keep_alive_s > 10 * client_expiry
    with connect(int(defaults.rsplit(":", 1)[1])) as sock:
        sock.sendall(get("/health/live"))
        assert read_response(sock)[0] == 200
        time.sleep(client_expiry + 0.5)
        sock.sendall(get("/health/live"))  # on the same connection, idle past the expiry
        assert read_response(sock)[0] == 200


# --------------------------------------------------------------------------- in process
class Waiter:
    """A stand-in connection for :class:`ConnectionPool`: records being closed."""

    def __init__(self, name: str, closed: list[str]) -> None:
        self.name, self._closed = name, closed

    def evict(self) -> None:
        self._closed.append(self.name)


def test_the_pool_closes_the_connection_that_has_waited_longest() -> None:
    evicted: list[str] = []
    pool = ConnectionPool(3, on_evict=lambda: evicted.append("counted"))
    closed: list[str] = []
    a, b, c, d, e = (Waiter(n, closed) for n in "abcde")
    for conn in (a, b, c):
        pool.opened(conn)  # type: ignore[arg-type]
    pool.busy(a)  # type: ignore[arg-type]  # a's request is being handled
    pool.waiting(b)  # type: ignore[arg-type]  # b was answered: it waits again, from now
    pool.opened(d)  # type: ignore[arg-type]
    assert closed == ["c"] and len(pool) == 3  # c has waited longest; a is busy
    pool.closing(d)  # type: ignore[arg-type]  # d had its last answer: first to go
    pool.opened(e)  # type: ignore[arg-type]
    assert closed == ["c", "d"]
    pool.busy(b)  # type: ignore[arg-type]
    pool.busy(e)  # type: ignore[arg-type]
    f = Waiter("f", closed)
    pool.opened(f)  # type: ignore[arg-type]
    assert closed == ["c", "d", "f"]  # every other one busy: the newcomer is the one closed
    assert evicted == ["counted"] * 3 and len(pool) == 3
    pool.closed(a)  # type: ignore[arg-type]
    assert len(pool) == 2


def test_a_listener_that_refuses_new_handshakes_still_serves_its_connections() -> None:
    with socket.create_server(("127.0.0.1", 0)) as listener:
        port = listener.getsockname()[1]
        with socket.create_connection(("127.0.0.1", port), timeout=5) as before:
            before.sendall(b"sent")
            assert refuse_new_handshakes(listener)
            late = socket.socket()
            late.settimeout(0.3)
            with late, pytest.raises(TimeoutError):  # its SYN is dropped: no connection
                late.connect(("127.0.0.1", port))
            accepted, _ = listener.accept()  # the one made before is in the queue, whole
            with accepted:
                assert accepted.recv(4) == b"sent"
                accepted.sendall(b"back")
                assert before.recv(4) == b"back"
