"""A real ``curve serve`` process on a free loopback port, for tests that need real HTTP.

Started, polled and stopped with :mod:`curve_client.processes`, the lifecycle the benchmarks use.
"""

from __future__ import annotations

import signal
import subprocess
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from curve_client.processes import child_env, free_port, http_ok, serve_command, stop
from curve_client.processes import wait_ready as wait_until_ready

__all__ = ["free_port", "live_server", "start_server", "stop", "wait_ready"]


def start_server(
    checkpoint: Path,
    port: int,
    *,
    preexec_fn: Callable[[], None] | None = None,
    **env: str,
) -> subprocess.Popen[bytes]:
    """``curve serve`` on ``checkpoint``, its output on one pipe; ``env`` sets ``CURVE_*``."""
    # No load balancer routes to a test's server: no lame duck, unless the test sets one.
    environ = child_env(CURVE_CHECKPOINT=str(checkpoint), CURVE_LOG_LEVEL="warning")
    environ.update({"CURVE_SHUTDOWN_LAME_DUCK_S": "0", **env})
    return subprocess.Popen(
        serve_command(port),
        env=environ,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        preexec_fn=preexec_fn,
    )


def wait_ready(process: subprocess.Popen[bytes], url: str, timeout_s: float = 180) -> None:
    """Return once ``url`` answers ``/health/ready`` with 200; fail if ``process`` exits first.

    180 s: importing torch and loading a checkpoint take seconds on a quiet machine, and over a
    minute on two cores busy with training runs.
    """

    def output() -> str:  # the pipe is read only once the server has exited (it would block)
        if process.poll() is None or process.stdout is None:
            return "(still running)"
        return process.stdout.read().decode(errors="replace")

    wait_until_ready(
        process, http_ok(f"{url}/health/ready"), what="curve serve", timeout_s=timeout_s, log=output
    )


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
