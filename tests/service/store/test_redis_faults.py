"""Redis faults against a real ``curve serve`` over a real ``redis-server``.

Each test starts its own ``redis-server`` (loopback, free port, an append-only file fsynced at
every write, so a restart keeps every acknowledged write) and its own ``curve serve`` over it,
and stops both by PID. The faults are real: the Redis process is stopped (SIGTERM), killed
(SIGKILL) or frozen (SIGSTOP), then started again on the same port or resumed; the service is
never restarted.

The client's contract, which the load test asserts frame by frame, is
:mod:`tests.redis_load`'s.
"""

from __future__ import annotations

import asyncio
import signal
import subprocess
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import pytest

from curve_client import processes
from curve_client.processes import free_port, http_ok, stop
from tests.live_server import start_server
from tests.redis_load import (
    PROBLEM,
    SessionLog,
    assert_store_unavailable,
    drain,
    frame,
    post_frames,
    stored_window,
)
from tests.redis_server import RedisServer, ensure_redis_server
from tests.service.helpers import WINDOW


# ---------------------------------------------------------------------- the stack
@dataclass
class Stack:
    """One ``redis-server`` and one ``curve serve`` over it; ``log`` is the server's output."""

    redis: RedisServer
    process: subprocess.Popen[bytes]
    url: str
    log: list[str] = field(default_factory=list, repr=False)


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
    log, reader = drain(process)
    running = Stack(redis, process, f"http://127.0.0.1:{port}", log)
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
async def _load_with_restart(stack: Stack, sig: signal.Signals, sessions: int) -> list[SessionLog]:
    logs = [SessionLog(f"load-{k}") for k in range(sessions)]
    until = time.monotonic() + 6.0
    async with httpx.AsyncClient(base_url=stack.url, timeout=15) as client:
        load = [asyncio.create_task(post_frames([client], log, until)) for log in logs]
        await asyncio.sleep(1.5)
        await asyncio.to_thread(stack.redis.stop, sig)
        await asyncio.sleep(1.0)
        await asyncio.to_thread(stack.redis.start)
        await asyncio.gather(*load)
    return logs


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
        outage = log.outage()
        assert outage == list(range(outage[0], outage[-1] + 1)), log.attempts
        assert outage[-1] < len(log.attempts) - 1, "no frame after the restart"
    with httpx.Client(base_url=stack.url, timeout=10) as client:
        assert client.get("/health/ready").status_code == 200
        for log in logs:
            stored_window(client, log)
    assert stack.process.poll() is None
