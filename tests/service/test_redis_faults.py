"""Redis faults against a real ``curve serve`` over a real ``redis-server``.

Each test starts its own ``redis-server`` (loopback, free port, an append-only file fsynced at
every write, so a restart keeps every acknowledged write) and its own ``curve serve`` over it,
and stops both by PID. The faults are real: the Redis process is stopped (SIGTERM), killed
(SIGKILL) or frozen (SIGSTOP), then started again on the same port or resumed; the service is
never restarted.

The client's contract, which the load test asserts frame by frame:

- a session request answers 200, or 503 ``store-unavailable`` with ``Retry-After`` (never
  another 5xx, never a stack trace), or, for a frame, 409 as below;
- a 503 on ``POST .../frames`` does not say whether the frame was applied: Redis may have run
  the append and died, or been cut off, before its reply arrived. The client retries the same
  frame; that retry answers 200 (it was not applied) or 409 ``frame-out-of-order`` with
  ``last_frame_index`` equal to that very frame (it was applied: the 409 is its
  acknowledgement). A 409 on a frame's first attempt, or one naming another index, is a bug;
- every acknowledged frame (200, or 409 as above) is in its session afterwards, in order.
"""

from __future__ import annotations

import asyncio
import signal
import subprocess
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import pytest

from curve_client import processes
from curve_client.processes import free_port, http_ok, stop
from tests.live_server import start_server
from tests.redis_server import RedisServer, ensure_redis_server
from tests.service.helpers import WINDOW, frame_json, random_sequence

STORE_UNAVAILABLE = "urn:curve:problem:store-unavailable"
FRAME_OUT_OF_ORDER = "urn:curve:problem:frame-out-of-order"
PROBLEM = "application/problem+json"
FRAMES = [frame_json(f) for f in random_sequence(23, 16)]


def frame(index: int) -> dict[str, Any]:
    """Frame ``index`` of any session: the 16 recorded ones, cycled, on a 10 Hz clock."""
    return {**FRAMES[index % len(FRAMES)], "frame_index": index, "timestamp": index / 10}


# ---------------------------------------------------------------------- the stack
@dataclass
class Stack:
    """One ``redis-server`` and one ``curve serve`` over it; ``log`` is the server's output."""

    redis: RedisServer
    process: subprocess.Popen[bytes]
    url: str
    log: list[str] = field(default_factory=list, repr=False)


def _drain(process: subprocess.Popen[bytes], into: list[str]) -> None:
    # Read the server's output as it comes: a full pipe would block its logging, and the server.
    assert process.stdout is not None
    for line in iter(process.stdout.readline, b""):
        into.append(line.decode(errors="replace"))


def wait_ready(stack: Stack, within_s: float = 30.0) -> None:
    """Until the server answers ready (:mod:`curve_client.processes`); its log if it exits."""
    processes.wait_ready(
        stack.process,
        http_ok(f"{stack.url}/health/ready", timeout_s=2),
        what="curve serve",
        timeout_s=within_s,
        every_s=0.05,
        log=lambda: "".join(stack.log[-50:]),
    )


@pytest.fixture
def stack(checkpoint_path: Path, tmp_path: Path) -> Iterator[Stack]:
    redis = RedisServer(ensure_redis_server(), aof_dir=tmp_path / "aof")
    redis.start()
    port = free_port()
    process = start_server(checkpoint_path, port, CURVE_SESSION_STORE=redis.url)
    running = Stack(redis, process, f"http://127.0.0.1:{port}")
    reader = threading.Thread(target=_drain, args=(process, running.log), daemon=True)
    reader.start()
    try:
        wait_ready(running)
        yield running
    finally:
        # uvicorn shuts down gracefully, then re-raises the signal it caught.
        code = stop(process)
        redis.stop()
        reader.join(timeout=5)
        assert code in (0, -signal.SIGTERM), "".join(running.log[-50:])
    # A 503 is logged as one warning line; an unhandled error (a 500) would leave its trace.
    assert not [line for line in running.log if "unhandled error" in line], "".join(running.log)


def assert_store_unavailable(response: httpx.Response, what: str = "") -> None:
    """503 ``store-unavailable`` as problem+json, with ``Retry-After`` and no stack trace."""
    assert response.status_code == 503, f"{what}: {response.text}"
    assert response.headers["content-type"].startswith(PROBLEM)
    assert int(response.headers["Retry-After"]) >= 1
    body = response.json()
    assert body["type"] == STORE_UNAVAILABLE and body["status"] == 503
    assert "Traceback" not in response.text and 'File "' not in response.text


def session_calls(client: httpx.Client, session_id: str, index: int) -> dict[str, httpx.Response]:
    """One of each session endpoint (a new session's first frame too)."""
    base = f"/v1/sessions/{session_id}"
    return {
        "POST frame": client.post(f"{base}/frames", json=frame(index)),
        "POST first frame": client.post("/v1/sessions/new/frames", json=frame(0)),
        "GET session": client.get(base),
        "GET graph": client.get(f"{base}/graph"),
        "DELETE": client.delete(base),
    }


def predict(client: httpx.Client) -> httpx.Response:
    return client.post("/v1/predict", json={"frames": [frame(k) for k in range(WINDOW)]})


# ---------------------------------------------------------------------- outage, recovery
@pytest.mark.slow
def test_redis_down_is_503_on_sessions_while_predict_works_then_it_recovers(
    stack: Stack,
) -> None:
    """Stopped by PID: not ready, sessions 503, stateless 200; back on the same port: all 200,
    the session as it was (AOF), and the same server process throughout."""
    with httpx.Client(base_url=stack.url, timeout=10) as client:
        for k in range(3):
            assert client.post("/v1/sessions/s/frames", json=frame(k)).status_code == 200
        assert client.get("/health/ready").status_code == 200

        stack.redis.stop()
        ready = client.get("/health/ready")
        assert ready.status_code == 503 and ready.headers["content-type"].startswith(PROBLEM)
        assert ready.json()["checks"] == {"model": True, "store": False}
        assert client.get("/health/live").status_code == 200  # no restart wanted: it is alive
        for name, response in session_calls(client, "s", 3).items():
            assert_store_unavailable(response, name)
        assert predict(client).status_code == 200

        stack.redis.start()  # same port, same append-only file; the service is left alone
        wait_ready(stack, within_s=10)
        session = client.get("/v1/sessions/s")
        assert session.status_code == 200 and session.json()["last_frame_index"] == 2
        assert client.post("/v1/sessions/s/frames", json=frame(3)).status_code == 200
        graph = client.get("/v1/sessions/s/graph").json()
        assert [f["frame_index"] for f in graph["frames"]] == [0, 1, 2, 3]
        assert client.post("/v1/sessions/other/frames", json=frame(0)).status_code == 200
        assert client.delete("/v1/sessions/other").status_code == 204
        assert predict(client).status_code == 200
    assert stack.process.poll() is None  # recovered without a restart


@pytest.mark.slow
def test_a_frozen_redis_is_503_within_the_socket_timeout_then_it_recovers(
    stack: Stack,
) -> None:
    """SIGSTOP: connections open but no answer (a hung server, a partition). Requests end in
    503 after the store's socket timeout (2 s), well before the request deadline (10 s)."""
    with httpx.Client(base_url=stack.url, timeout=15) as client:
        assert client.post("/v1/sessions/s/frames", json=frame(0)).status_code == 200
        assert stack.redis.process is not None
        stack.redis.process.send_signal(signal.SIGSTOP)
        try:
            started = time.monotonic()
            assert client.get("/health/ready").status_code == 503
            assert_store_unavailable(client.get("/v1/sessions/s"))
            assert predict(client).status_code == 200
            assert time.monotonic() - started < 8  # two socket timeouts, then predict
        finally:
            stack.redis.process.send_signal(signal.SIGCONT)
        wait_ready(stack, within_s=10)
        assert client.post("/v1/sessions/s/frames", json=frame(1)).status_code == 200
        assert client.get("/v1/sessions/s").json()["last_frame_index"] == 1


# ---------------------------------------------------------------------- restart under load
@dataclass
class SessionLog:
    """What one closed-loop client saw: every attempt, and the frames acknowledged."""

    session_id: str
    attempts: list[tuple[int, int, str | None]] = field(default_factory=list)  # index, status, type
    acknowledged: list[int] = field(default_factory=list)
    answered: dict[int, float] = field(default_factory=dict)  # 200s: collision_probability
    next_index: int = 0
    maybe_applied: bool = False  # the current frame's last attempt was a 503


async def _post_frames(client: httpx.AsyncClient, log: SessionLog, until: float) -> None:
    """Post frames 0, 1, 2, ... one after another; retry a frame after a 503 (briefly: the
    contract is the header, a test cannot wait out ``Retry-After`` at every outage)."""
    while time.monotonic() < until:
        index = log.next_index
        response = await client.post(f"/v1/sessions/{log.session_id}/frames", json=frame(index))
        status = response.status_code
        kind = response.json().get("type") if status != 200 else None
        log.attempts.append((index, status, kind))
        if status == 200:
            body = response.json()
            # The prediction saw the whole window: frames 0..index were all posted, one stored
            # per index, so fewer than min(T, index + 1) would be a frame lost (say, at the
            # restart: the window is all that holds it, and it is soon trimmed away).
            assert body["frame_index"] == index
            assert body["window"]["frames"] == min(WINDOW, index + 1), (index, body["window"])
            log.acknowledged.append(index)
            log.answered[index] = body["collision_probability"]
        elif status == 409:
            # Only a retry of a frame whose earlier attempt may have been applied, and only
            # saying that this very frame is the session's last: the acknowledgement it missed.
            assert log.maybe_applied, f"409 on a first attempt: {response.text}"
            assert kind == FRAME_OUT_OF_ORDER
            assert response.json()["last_frame_index"] == index, response.text
            log.acknowledged.append(index)
        else:
            assert_store_unavailable(response)
            log.maybe_applied = True
            await asyncio.sleep(0.02)
            continue
        log.next_index, log.maybe_applied = index + 1, False


async def _load_with_restart(stack: Stack, sig: signal.Signals, sessions: int) -> list[SessionLog]:
    logs = [SessionLog(f"load-{k}") for k in range(sessions)]
    until = time.monotonic() + 6.0
    async with httpx.AsyncClient(base_url=stack.url, timeout=15) as client:
        load = [asyncio.create_task(_post_frames(client, log, until)) for log in logs]
        await asyncio.sleep(1.5)
        await asyncio.to_thread(stack.redis.stop, sig)
        await asyncio.sleep(1.0)
        await asyncio.to_thread(stack.redis.start)
        await asyncio.gather(*load)
    return logs


def _window(client: httpx.Client, log: SessionLog) -> list[int]:
    """The session's stored frame indices, after checking its last one against the client's."""
    session = client.get(f"/v1/sessions/{log.session_id}")
    assert session.status_code == 200, session.text
    last = session.json()["last_frame_index"]
    # the last acknowledged frame, or the one after it when its unanswered try was applied
    assert log.acknowledged[-1] <= last <= log.acknowledged[-1] + int(log.maybe_applied)
    if last in log.answered:  # the stored prediction is the one the client was given
        assert session.json()["collision_probability"] == log.answered[last]
    graph = client.get(f"/v1/sessions/{log.session_id}/graph")
    assert graph.status_code == 200, graph.text
    stored = [f["frame_index"] for f in graph.json()["frames"]]
    assert stored == list(range(max(0, last - WINDOW + 1), last + 1))  # none lost, none reordered
    return stored


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL], ids=["stopped", "killed"])
def test_redis_restarted_under_load_loses_no_acknowledged_frame(
    stack: Stack, sig: signal.Signals
) -> None:
    logs = asyncio.run(_load_with_restart(stack, sig, sessions=6))
    statuses = [status for log in logs for _, status, _ in log.attempts]
    assert set(statuses) <= {200, 409, 503}
    assert 503 in statuses, "the restart never reached the load"
    for log in logs:
        assert log.acknowledged == sorted(set(log.acknowledged))
        # One outage, one unbroken run of 503s: no stale pooled connection fails a request
        # after Redis is back, and frames are served after it (no restart of the service).
        outage = [k for k, (_, status, _) in enumerate(log.attempts) if status == 503]
        assert outage == list(range(outage[0], outage[-1] + 1)), log.attempts
        assert outage[-1] < len(log.attempts) - 1, "no frame after the restart"
    with httpx.Client(base_url=stack.url, timeout=10) as client:
        assert client.get("/health/ready").status_code == 200
        for log in logs:
            stored = _window(client, log)
            recent = [k for k in log.acknowledged if k > log.acknowledged[-1] - WINDOW]
            assert set(recent) <= set(stored), (recent, stored)
    assert stack.process.poll() is None
