"""Child processes on loopback: start one, wait until it answers, stop it by its PID.

The one lifecycle the benchmarks, the soak and the tests share for every process they start
(``curve serve``, the benchmark apps, ``redis-server``, Prometheus, nginx, Chromium):

    with running(command, http_ok(f"{url}/health/ready"), what="curve serve", timeout_s=120):
        ...

Only the process started here is ever signalled (by its PID, or by the process group it leads
when started with ``group=True``): never a process found by name.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any

import httpx

Ready = Callable[[], bool]


class ProcessFailed(RuntimeError):
    """A child process exited before it was ready, or was not ready in time."""


def free_port() -> int:
    """A TCP port free on loopback now (the kernel's choice)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def child_env(**env: str) -> dict[str, str]:
    """This process's environment without its ``CURVE_*`` variables, plus ``env``: a child
    server is configured by its caller only, never by what the caller's shell happens to set."""
    environ = {k: v for k, v in os.environ.items() if not k.startswith("CURVE_")}
    environ.update(env)
    return environ


def serve_command(port: int) -> list[str]:
    """``curve serve`` on ``127.0.0.1:port``, run by this interpreter."""
    return [sys.executable, "-m", "curve_core.cli", "serve", "--host", "127.0.0.1",
            "--port", str(port)]  # fmt: skip


def http_ok(url: str, timeout_s: float = 1.0) -> Ready:
    """A readiness probe: ``GET url`` answers 200 (a refused connection is not ready yet)."""

    def ready() -> bool:
        try:
            return httpx.get(url, timeout=timeout_s).status_code == 200
        except httpx.TransportError:
            return False

    return ready


def wait_ready(
    process: subprocess.Popen[Any],
    ready: Ready,
    *,
    what: str,
    timeout_s: float,
    every_s: float = 0.1,
    log: Callable[[], str] | None = None,
) -> None:
    """Return once ``ready()`` is true; raise :class:`ProcessFailed` if ``process`` exits first
    or ``timeout_s`` passes.

    Args:
        process (subprocess.Popen): the child being waited on.
        ready (Callable[[], bool]): the probe, called every ``every_s`` seconds.
        what (str): the child's name in the error message.
        timeout_s (float): how long to wait in all.
        every_s (float, optional): the pause between probes (default: 0.1).
        log (Callable[[], str], optional): the child's output so far, appended to the message
            (default: None). It is called while the child may still run: one that reads a
            pipe must not block on a live child.
    """
    deadline = time.monotonic() + timeout_s
    while not ready():
        if process.poll() is not None:
            raise ProcessFailed(f"{what} exited with {process.returncode}{_output(log)}")
        if time.monotonic() > deadline:
            raise ProcessFailed(f"{what} was not ready within {timeout_s:g} s{_output(log)}")
        time.sleep(every_s)


def _output(log: Callable[[], str] | None) -> str:
    return "" if log is None else f": {log()}"


def stop(
    process: subprocess.Popen[Any],
    sig: int = signal.SIGTERM,
    *,
    grace_s: float = 15.0,
    group: bool = False,
) -> int:
    """Send ``sig`` to ``process`` (or to the group it leads), wait up to ``grace_s`` for it to
    exit, then ``SIGKILL`` it; return its exit code (``-N`` for death by signal ``N``).

    A process that has already exited is only reaped.
    """
    if process.poll() is None:
        _signal(process, sig, group)
        try:
            process.wait(timeout=grace_s)
        except subprocess.TimeoutExpired:
            _signal(process, signal.SIGKILL, group)
            process.wait()
    return process.returncode


def _signal(process: subprocess.Popen[Any], sig: int, group: bool) -> None:
    try:
        if group:
            os.killpg(process.pid, sig)  # the group this child leads (start_new_session)
        else:
            process.send_signal(sig)
    except ProcessLookupError:  # it exited between the poll and the signal
        pass


@contextmanager
def running(
    command: Sequence[str],
    ready: Ready,
    *,
    what: str,
    timeout_s: float,
    every_s: float = 0.1,
    sig: int = signal.SIGTERM,
    grace_s: float = 15.0,
    group: bool = False,
    log: Callable[[], str] | None = None,
    **popen: Any,
) -> Iterator[subprocess.Popen[Any]]:
    """Start ``command``, wait until ``ready()`` (:func:`wait_ready`), yield the process; stop it
    (:func:`stop` with ``sig`` and ``grace_s``) when the block ends, however it ends.

    ``group=True`` starts it in a new session and signals the whole group (a browser's renderers
    with it); ``popen`` goes to :class:`subprocess.Popen` (``env``, ``cwd``, ``stdout``, ...).
    """
    process = subprocess.Popen(list(command), start_new_session=group, **popen)
    try:
        wait_ready(process, ready, what=what, timeout_s=timeout_s, every_s=every_s, log=log)
        yield process
    finally:
        stop(process, sig, grace_s=grace_s, group=group)
