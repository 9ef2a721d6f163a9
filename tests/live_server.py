"""A real ``curve serve`` process on a free loopback port, for tests that need real HTTP."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import httpx


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_server(
    checkpoint: Path,
    port: int,
    *,
    preexec_fn: Callable[[], None] | None = None,
    **env: str,
) -> subprocess.Popen[bytes]:
    environ = {k: v for k, v in os.environ.items() if not k.startswith("CURVE_")}
    # No load balancer routes to a test's server: no lame duck, unless the test sets one.
    environ.update(CURVE_CHECKPOINT=str(checkpoint), CURVE_LOG_LEVEL="warning")
    environ.update({"CURVE_SHUTDOWN_LAME_DUCK_S": "0", **env})
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "curve_core.cli",
            "serve",
            "--host",
            "127.0.0.1",
            "--port",
            str(port),
        ],
        env=environ,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        preexec_fn=preexec_fn,
    )


def stop(process: subprocess.Popen[bytes]) -> int:
    if process.poll() is None:
        os.kill(process.pid, signal.SIGTERM)
        try:
            return process.wait(timeout=15)
        except subprocess.TimeoutExpired:
            os.kill(process.pid, signal.SIGKILL)
            process.wait()
    return process.returncode


def wait_ready(process: subprocess.Popen[bytes], url: str, timeout_s: float = 180) -> None:
    """Return once ``url`` answers ``/health/ready`` with 200; fail if ``process`` exits first.

    180 s: importing torch and loading a checkpoint take seconds on a quiet machine, and over a
    minute on two cores busy with training runs.
    """
    deadline = time.monotonic() + timeout_s
    while True:
        assert process.poll() is None, process.stdout.read().decode()  # type: ignore[union-attr]
        try:
            if httpx.get(f"{url}/health/ready", timeout=1).status_code == 200:
                return
        except httpx.TransportError:
            pass
        assert time.monotonic() < deadline, "server did not become ready"
        time.sleep(0.1)


@contextmanager
def live_server(checkpoint: Path, **env: str) -> Iterator[str]:
    """Start a server, wait until it is ready, yield its URL; stop it (gracefully) after."""
    port = free_port()
    process = start_server(checkpoint, port, **env)
    url = f"http://127.0.0.1:{port}"
    try:
        wait_ready(process, url)
        yield url
    finally:
        # uvicorn shuts down gracefully, then re-raises the signal it caught.
        assert stop(process) in (0, -signal.SIGTERM)
