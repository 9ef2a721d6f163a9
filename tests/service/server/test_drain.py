"""The drain on SIGTERM: readiness 503 at once, no new session, every request answered in time."""

from __future__ import annotations

import asyncio
import os
import signal
import time
from collections import Counter
from pathlib import Path
from typing import Any

import httpx
import pytest
from fastapi.testclient import TestClient
from prometheus_client.parser import text_string_to_metric_families

from service.drain import Drain
from service.main import create_app
from tests.live_server import free_port, start_server, stop, wait_ready
from tests.service.helpers import WINDOW, Gate, frame_json, random_sequence, running

FRAMES = [frame_json(f) for f in random_sequence(3, WINDOW)]
PROBLEM = "application/problem+json"


def rejected(text: str, reason: str) -> float:
    for family in text_string_to_metric_families(text):
        for s in family.samples:
            if s.name == "curve_requests_rejected_total" and s.labels == {"reason": reason}:
                return s.value
    return 0.0


def assert_shutting_down(response: httpx.Response) -> None:
    assert response.status_code == 503, response.text
    assert response.headers["content-type"] == PROBLEM
    assert response.json()["type"] == "urn:curve:problem:shutting-down"
    assert response.headers["retry-after"] == "2"


# --------------------------------------------------------------------------- in process
def test_a_draining_server_is_not_ready_and_starts_no_session_but_serves_the_rest(
    make_client,
) -> None:
    client: TestClient = make_client(retry_after_s=2)
    assert client.post("/v1/sessions/old/frames", json=FRAMES[0]).status_code == 200
    client.app.state.drain.signal()  # what the serve command does in the SIGTERM handler

    for path in ("/health/ready", "/v2/health/ready"):
        ready = client.get(path)
        assert ready.status_code == 503 and ready.headers["content-type"] == PROBLEM, path
        assert ready.json()["draining"] is True
    assert client.get("/health/live").status_code == 200  # draining is not dead
    assert_shutting_down(client.post("/v1/sessions/new/frames", json=FRAMES[0]))
    assert client.get("/v1/sessions/new").status_code == 404
    assert client.post("/v1/sessions/old/frames", json=FRAMES[1]).status_code == 200
    assert client.post("/v1/predict", json={"frames": FRAMES[:2]}).status_code == 200
    assert rejected(client.get("/metrics").text, "shutting_down") == 1


@pytest.mark.anyio
async def test_a_request_unanswered_at_the_end_of_the_grace_gets_a_problem_not_a_500(
    make_settings,
) -> None:
    app = create_app(make_settings(retry_after_s=2))
    async with running(app) as client:
        gate = Gate(app)
        computing = asyncio.create_task(client.post("/v1/sessions/a/frames", json=FRAMES[0]))
        await asyncio.to_thread(gate.entered.wait, 5)
        queued = asyncio.create_task(client.post("/v1/predict", json={"frames": FRAMES[:1]}))
        await asyncio.sleep(0.05)
        started = time.monotonic()
        app.state.drain.begin(0.2)
        answers = await asyncio.gather(computing, queued)
        assert time.monotonic() - started < 2  # cut off at the deadline, not when compute ends
        for response in answers:
            assert_shutting_down(response)
            assert response.headers["connection"] == "close"
        # One that comes after the deadline is cut off at its first wait.
        assert_shutting_down(await client.post("/v1/predict", json={"frames": FRAMES[:1]}))
        gate.opened.set()
        assert app.state.store._sessions == {}  # a's first frame was never applied
        assert app.state.drain.in_flight == 0
        assert rejected((await client.get("/metrics")).text, "shutting_down") >= 2


@pytest.mark.anyio
async def test_the_drain_cuts_off_tracked_requests_and_spares_released_ones() -> None:
    drain = Drain()

    async def request(release: bool) -> str:
        try:
            async with asyncio.timeout_at(drain.deadline) as cutoff:
                drain.track(cutoff)
                try:
                    if release:  # its answer started
                        drain.release(cutoff)
                    await asyncio.sleep(0.3)
                finally:
                    drain.release(cutoff)
                return "answered"
        except TimeoutError:
            return "cut off"

    tasks = [asyncio.create_task(request(release)) for release in (False, True)]
    await asyncio.sleep(0.01)
    assert drain.in_flight == 1
    drain.begin(0.05)
    assert drain.draining and drain.deadline is not None
    assert await asyncio.gather(*tasks) == ["cut off", "answered"]
    assert drain.in_flight == 0


# --------------------------------------------------------------------------- a real server
async def predicts_in_flight(url: str, n: int) -> tuple[list[asyncio.Task[Any]], Any]:
    """``n`` predicts on ``n`` connections, returned once each has been sent whole."""
    sent = asyncio.Semaphore(0)

    async def trace(event: str, info: dict[str, Any]) -> None:
        if event == "http11.send_request_body.complete":
            sent.release()

    client = httpx.AsyncClient(
        base_url=url,
        timeout=30,
        limits=httpx.Limits(max_connections=n, max_keepalive_connections=0),
    )
    body = {"frames": FRAMES}
    tasks = [
        asyncio.create_task(client.post("/v1/predict", json=body, extensions={"trace": trace}))
        for _ in range(n)
    ]
    for _ in range(n):
        await asyncio.wait_for(sent.acquire(), 30)
    await asyncio.sleep(0.3)  # the server reads them (its worker waits to fill a batch)
    return tasks, client


async def first_503(url: str, path: str, method: str = "GET", **kwargs: Any) -> httpx.Response:
    """Poll ``path`` on fresh connections until it answers 503 (within the lame duck)."""
    async with httpx.AsyncClient(base_url=url, timeout=5) as probe:
        for _ in range(40):
            response = await probe.request(method, path, headers={"connection": "close"}, **kwargs)
            if response.status_code == 503:
                return response
            await asyncio.sleep(0.02)
    raise AssertionError(f"{path} never answered 503")


SCENARIOS = {
    # The worker waits 1 s to fill a batch: every predict is answered within the grace.
    "finish": dict(grace=8, lame_duck=2, batch_wait_ms=1000),
    # It would wait 30 s: every predict is still unanswered when the 2 s grace ends.
    "cut-off": dict(grace=2, lame_duck=0, batch_wait_ms=30_000),
}


@pytest.mark.slow
@pytest.mark.anyio
@pytest.mark.parametrize("scenario", list(SCENARIOS))
async def test_sigterm_answers_every_request_in_flight_and_exits_within_the_grace(
    checkpoint_path: Path, scenario: str
) -> None:
    grace, lame_duck, wait_ms = SCENARIOS[scenario].values()
    port = free_port()
    process = start_server(
        checkpoint_path,
        port,
        CURVE_SHUTDOWN_GRACE_S=str(grace),
        CURVE_SHUTDOWN_LAME_DUCK_S=str(lame_duck),
        CURVE_BATCH_MAX_SIZE="64",
        CURVE_BATCH_MAX_WAIT_MS=str(wait_ms),
        CURVE_RETRY_AFTER_S="2",
    )
    url = f"http://127.0.0.1:{port}"
    try:
        await asyncio.to_thread(wait_ready, process, url)
        tasks, client = await predicts_in_flight(url, 12)
        signalled = time.monotonic()
        os.kill(process.pid, signal.SIGTERM)
        if lame_duck:  # the listener is still open: probes and new sessions get their 503
            ready = await first_503(url, "/health/ready")
            assert ready.headers["content-type"] == PROBLEM and ready.json()["draining"]
            new = await first_503(url, "/v1/sessions/new/frames", "POST", json=FRAMES[0])
            assert_shutting_down(new)
        answers = await asyncio.gather(*tasks)
        await client.aclose()
        code = await asyncio.to_thread(process.wait, grace + 5)
        exited_after = time.monotonic() - signalled
    finally:
        stop(process)
    if scenario == "finish":
        assert [r.status_code for r in answers] == [200] * len(answers)
        assert exited_after < grace
    else:
        for response in answers:  # problem+json, never uvicorn's text/plain 500
            assert_shutting_down(response)
        assert grace - 0.5 < exited_after < grace + 1.5
    assert code in (0, -signal.SIGTERM)


# ---------------------------------------------------------------------- no reset at the close
ASK = b"GET /v1/model HTTP/1.1\r\nHost: test\r\n\r\n"
NOT_CONNECTED = "not connected"  # refused or timed out: the request never reached the server
Stream = tuple[asyncio.StreamReader, asyncio.StreamWriter]


async def answer(reader: asyncio.StreamReader) -> tuple[int, bool]:
    """A response's status, and whether it closes its connection."""
    head = (await reader.readuntil(b"\r\n\r\n")).decode("latin-1").split("\r\n")
    headers = dict(line.lower().split(": ", 1) for line in head[1:] if line)
    await reader.readexactly(int(headers.get("content-length", 0)))
    return int(head[0].split()[1]), headers.get("connection") == "close"


async def ask(port: int, seen: Counter[str | int], stream: Stream | None = None) -> Stream | None:
    """One request, on ``stream`` or a new connection; the stream if it stays open."""
    if stream is None:
        try:
            stream = await asyncio.wait_for(asyncio.open_connection("127.0.0.1", port), 3)
        except (OSError, TimeoutError):
            seen[NOT_CONNECTED] += 1
            return None
    reader, writer = stream
    try:
        writer.write(ASK)
        await writer.drain()
        status, close = await asyncio.wait_for(answer(reader), 10)
    except (ConnectionError, asyncio.IncompleteReadError, TimeoutError) as exc:
        seen[type(exc).__name__] += 1  # it reached the server and got no answer
        writer.close()
        return None
    seen[status] += 1
    if close:
        writer.close()
        return None
    return stream


async def keep_alive_client(port: int, seen: Counter[str | int], until: float) -> None:
    stream = None
    while time.monotonic() < until:
        stream = await ask(port, seen, stream)
        await asyncio.sleep(0.005)
    if stream is not None:
        stream[1].close()


async def fresh_connections(port: int, seen: Counter[str | int], until: float) -> None:
    asked = []
    while time.monotonic() < until:
        asked.append(asyncio.create_task(ask(port, seen)))
        await asyncio.sleep(0.01)
    for stream in await asyncio.gather(*asked):
        if stream is not None:
            stream[1].close()


@pytest.mark.slow
@pytest.mark.anyio
async def test_the_listener_closes_without_resetting_a_connection_that_reached_it(
    checkpoint_path: Path,
) -> None:
    """20 keep-alive clients and a new connection every 10 ms, from 0.5 s before the signal to
    well after the listener closed (1 s after it): every request on a connection the server
    accepted is answered; the rest were refused before they could send anything."""
    port = free_port()
    process = start_server(
        checkpoint_path, port, CURVE_SHUTDOWN_LAME_DUCK_S="1", CURVE_SHUTDOWN_GRACE_S="5"
    )
    try:
        await asyncio.to_thread(wait_ready, process, f"http://127.0.0.1:{port}")
        seen: Counter[str | int] = Counter()
        until = time.monotonic() + 3.0
        load = [asyncio.create_task(keep_alive_client(port, seen, until)) for _ in range(20)]
        load.append(asyncio.create_task(fresh_connections(port, seen, until)))
        await asyncio.sleep(0.5)
        os.kill(process.pid, signal.SIGTERM)
        await asyncio.gather(*load)
        assert await asyncio.to_thread(process.wait, 10) in (0, -signal.SIGTERM)
    finally:
        stop(process)
    unanswered = {k: n for k, n in seen.items() if k not in (200, NOT_CONNECTED)}
    assert unanswered == {}, seen
    assert seen[200] > 100 and seen[NOT_CONNECTED] > 0, seen  # both sides of the close
