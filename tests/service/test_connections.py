"""Connection limits and strict bodies: read timeout, header size, concurrency, UTF-8 only, and
the detection cap checked before the schema validates every detection."""

from __future__ import annotations

import json
import socket
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pydantic
import pytest
from fastapi.testclient import TestClient

from service.main import create_app
from service.server import BACKSTOP_S, GuardedHttpToolsProtocol, uvicorn_config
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
        shutdown_grace_s=12,
        shutdown_lame_duck_s=2,
        retry_after_s=5,
    )
    config = uvicorn_config(create_app(settings), settings)
    assert config.timeout_keep_alive == 3
    assert config.limit_concurrency == 77
    assert config.timeout_lame_duck == 2
    assert config.timeout_graceful_shutdown == 12 - 2 + BACKSTOP_S
    assert issubclass(config.http, GuardedHttpToolsProtocol)
    limits = config.http.limits
    assert (limits.read_timeout_s, limits.max_header_bytes, limits.retry_after_s) == (4.5, 4096, 5)
    no_limit = make_settings(limit_concurrency=0)
    assert uvicorn_config(create_app(no_limit), no_limit).limit_concurrency is None


def test_the_defaults_are_safe() -> None:
    s = Settings()
    assert (s.keep_alive_s, s.read_timeout_s, s.max_header_bytes) == (5, 10.0, 16_384)
    assert (s.limit_concurrency, s.shutdown_grace_s, s.shutdown_lame_duck_s) == (1024, 30.0, 1)


def test_the_lame_duck_must_fit_in_the_grace() -> None:
    with pytest.raises(pydantic.ValidationError, match="shorter than the grace"):
        Settings(shutdown_grace_s=2, shutdown_lame_duck_s=2)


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


@pytest.mark.slow
def test_over_the_concurrency_limit_a_request_gets_a_problem_but_liveness_answers(
    server: tuple[str, int],
) -> None:
    port = server[1]
    held = [connect(port) for _ in range(LIMIT)]  # open, not yet sending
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
        with connect(port) as sock:  # a busy process is alive: no restart for it
            sock.sendall(get("/health/live"))
            assert read_response(sock)[0] == 200
    finally:
        for sock in held:
            sock.close()
    time.sleep(0.2)  # the server sees them go
    with connect(port) as sock:
        sock.sendall(get("/v1/sessions/busy"))
        assert read_response(sock)[0] == 404  # the refused frame created nothing
    with connect(port) as sock:  # counted, though the app never saw it
        sock.sendall(get("/metrics"))
        metrics = read_response(sock)[2].decode()
    assert 'curve_requests_rejected_total{reason="concurrency_limit"} 1.0' in metrics
