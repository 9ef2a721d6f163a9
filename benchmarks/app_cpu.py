"""The app's own CPU per frame, without sockets: the echo app against the service, in process.

    python -m benchmarks.app_cpu [--sessions 64] [--frames 20] [--rounds 3]

Drives each ASGI app directly (the scope, ``receive`` and ``send`` of one HTTP request built here,
no server, no client), ``sessions`` sessions at once posting ``frames`` frames of 10 detections
each in order, and charges the process's CPU (``time.process_time``) over ``rounds`` rounds after
a warm-up round. For the service it also reports the CPU of the inference thread alone. What
``make bench`` measures through HTTP minus this is the server's socket and HTTP parsing work.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import uvloop

from curve_core.frame_json import synthetic_frame
from service.settings import DEFAULT_CHECKPOINT

ASGIApp = Callable[..., Any]


def _scope(path: str, body: bytes) -> dict[str, Any]:
    headers = [(b"host", b"bench"), (b"content-type", b"application/json"),
               (b"content-length", str(len(body)).encode())]  # fmt: skip
    return {
        "type": "http", "asgi": {"version": "3.0"}, "http_version": "1.1", "method": "POST",
        "scheme": "http", "path": path, "raw_path": path.encode(),
        "query_string": b"include_graph=false", "root_path": "", "headers": headers,
        "client": ("127.0.0.1", 1), "server": ("127.0.0.1", 80), "state": {},
    }  # fmt: skip


async def _post(app: ASGIApp, path: str, body: bytes) -> int:
    sent, status = False, []

    async def receive() -> dict[str, Any]:
        nonlocal sent
        if not sent:
            sent = True
            return {"type": "http.request", "body": body, "more_body": False}
        await asyncio.Event().wait()  # the client never goes away
        raise AssertionError("unreachable")

    async def send(message: dict[str, Any]) -> None:
        if message["type"] == "http.response.start":
            status.append(message["status"])

    await app(_scope(path, body), receive, send)
    return status[0]


async def _round(app: ASGIApp, bodies: Sequence[Sequence[bytes]], prefix: str) -> None:
    async def session(k: int) -> None:
        for body in bodies[k]:
            status = await _post(app, f"/v1/sessions/{prefix}-{k}/frames", body)
            if status != 200:
                raise RuntimeError(f"a frame was answered {status}")

    await asyncio.gather(*(session(k) for k in range(len(bodies))))


async def measure(kind: str, sessions: int, frames: int, rounds: int) -> dict[str, float]:
    """CPU ms per frame of ``kind`` (``echo`` or ``service``), and the model thread's share."""
    rng = np.random.default_rng(0)
    bodies = [
        [json.dumps(synthetic_frame(rng, i, 10)).encode() for i in range(frames)]
        for _ in range(sessions)
    ]
    model_cpu = [0.0]
    if kind == "echo":
        from benchmarks.echo_app import app

        lifespan = None
    else:
        from service.main import create_app
        from service.settings import Settings

        app = create_app(Settings(checkpoint=DEFAULT_CHECKPOINT))
        lifespan = app.router.lifespan_context(app)
        await lifespan.__aenter__()
        worker = app.state.engine.worker
        compute = worker.compute

        def timed(jobs: Any) -> Any:
            start = time.thread_time()
            try:
                return compute(jobs)
            finally:
                model_cpu[0] += time.thread_time() - start

        worker.compute = timed
    try:
        await _round(app, bodies, "warm")
        model_cpu[0] = 0.0
        cpu = time.process_time()
        for r in range(rounds):
            await _round(app, bodies, f"r{r}")
        cpu = time.process_time() - cpu
    finally:
        if lifespan is not None:
            await lifespan.__aexit__(None, None, None)
    n = rounds * sessions * frames
    return {"cpu_ms_per_frame": round(1e3 * cpu / n, 3),
            "model_thread_ms_per_frame": round(1e3 * model_cpu[0] / n, 3)}  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--sessions", type=int, default=64)
    parser.add_argument("--frames", type=int, default=20)
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args(argv)
    for kind in ("echo", "service"):
        figures = uvloop.run(measure(kind, args.sessions, args.frames, args.rounds))
        print(kind, figures)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
