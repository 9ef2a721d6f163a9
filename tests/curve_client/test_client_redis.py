"""``CurveClient`` rides out a Redis outage: a real ``curve serve`` over a real ``redis-server``
that is stopped (SIGTERM) while a stream posts, and started again on the same port.

The service answers the session's frames with 503 ``store-unavailable`` meanwhile; the client
retries each after its ``Retry-After`` and every frame is acknowledged, in order, none raised.
"""

from __future__ import annotations

import logging
import subprocess
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from curve_client import CurveClient, RetryPolicy
from tests.live_server import free_port, start_server, stop, wait_ready
from tests.redis_server import RedisServer, ensure_redis_server
from tests.service.helpers import WINDOW, frame_json, random_sequence

FRAMES = [frame_json(f) for f in random_sequence(41, 8)]


def frame(index: int) -> dict[str, Any]:
    return {**FRAMES[index % len(FRAMES)], "frame_index": index}


def _drain(process: subprocess.Popen[bytes]) -> None:
    # The server logs each 503: read its output as it comes, or a full pipe would stall it.
    assert process.stdout is not None
    for _ in iter(process.stdout.readline, b""):
        pass


@pytest.fixture
def stack(checkpoint_path: Path, tmp_path: Path) -> Iterator[tuple[RedisServer, str]]:
    redis = RedisServer(ensure_redis_server(), aof_dir=tmp_path / "aof")
    redis.start()
    port = free_port()
    process = start_server(checkpoint_path, port, CURVE_SESSION_STORE=redis.url)
    url = f"http://127.0.0.1:{port}"
    try:
        wait_ready(process, url, timeout_s=120)
        threading.Thread(target=_drain, args=(process,), daemon=True).start()
        yield redis, url
    finally:
        stop(process)
        redis.stop()


@pytest.mark.slow
def test_a_stream_rides_out_a_redis_restart(
    stack: tuple[RedisServer, str], caplog: pytest.LogCaptureFixture
) -> None:
    redis, url = stack
    caplog.set_level(logging.INFO, logger="curve_client")
    retry = RetryPolicy(attempts=20, backoff_s=0.05, max_backoff_s=0.2)
    acknowledged: list[int] = []
    failed: list[BaseException] = []
    until = time.monotonic() + 5.0

    def stream() -> None:
        try:
            with CurveClient(url, retry=retry, include_graph=False) as client:
                while time.monotonic() < until:
                    acknowledged.append(
                        client.post_frame("car", frame(len(acknowledged))).frame_index
                    )
        except BaseException as exc:  # the assertion below shows it
            failed.append(exc)

    poster = threading.Thread(target=stream)
    poster.start()
    time.sleep(1.0)
    redis.stop()
    with CurveClient(url) as other:
        time.sleep(0.5)
        assert other.predict([frame(k) for k in range(WINDOW)]).window.frames == WINDOW
    time.sleep(1.0)
    redis.start()  # same port, same append-only file
    poster.join(timeout=60)
    assert not poster.is_alive() and not failed, failed
    assert acknowledged == list(range(len(acknowledged)))  # every frame, in order
    retried = [r.getMessage() for r in caplog.records if "503 store-unavailable" in r.getMessage()]
    assert retried, "the outage never reached the stream"
    with CurveClient(url) as client:
        info = client.session("car")
        assert info.last_frame_index == acknowledged[-1]
        stored = [g.frame_index for g in client.graph("car").frames]
        assert stored == list(range(acknowledged[-1] - WINDOW + 1, acknowledged[-1] + 1))
