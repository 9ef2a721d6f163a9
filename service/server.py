"""The uvicorn server of ``curve serve``: connection limits and a drain on SIGTERM.

uvicorn gives keep-alive, ``limit_concurrency`` and a graceful-shutdown timeout, but no read
timeout (a connection that never sends its request is held for good), no limit on header
size (httptools took 8 MB of one header here), a text/plain 503 for the concurrency limit and a
text/plain 500 for whatever is still running when its shutdown timeout ends. This module adds
(to the httptools protocol, which the serve extra installs with ``uvicorn[standard]``; h11, and
so its ``h11_max_incomplete_event_size``, is not used):

- :class:`GuardedHttpToolsProtocol`: ``CURVE_READ_TIMEOUT_S`` (a request's headers and body
  must arrive in time, else the connection is closed), ``CURVE_MAX_HEADER_BYTES`` (431
  problem+json) and the concurrency-limit 503 as problem+json, with ``/health/live`` exempt
  (a busy process is alive: its liveness probe must not get it restarted);
- :class:`DrainingServer`: on SIGTERM, :class:`service.drain.Drain` starts at once (readiness
  503, no new session), uvicorn keeps accepting for ``CURVE_SHUTDOWN_LAME_DUCK_S``, and every
  request is answered by ``CURVE_SHUTDOWN_GRACE_S`` after the signal
  (:class:`service.middleware.DrainMiddleware`); uvicorn's own timeout is a backstop after it.

Several workers (``CURVE_WORKERS`` > 1, allowed with a shared session store only: the settings
refuse it with ``memory``). :func:`serve_workers` binds the listening socket once in the parent,
then starts that many child processes (multiprocessing ``spawn``: nothing of the parent's torch
or event loop is inherited). Each child builds the app with ``create_app(settings)``, so it has
its own model, inference thread, queue and metrics, and runs a :class:`DrainingServer` on the
shared socket (the kernel hands each new connection to one of them). The parent serves nothing:

- SIGTERM or SIGINT is forwarded as SIGTERM to every worker, from the parent's signal handler,
  so each starts its drain at once; a second SIGINT (Ctrl+C twice) is forwarded as SIGINT, which
  makes uvicorn quit without waiting. The parent waits for the workers (for the grace, the
  backstop and :data:`WORKER_STOP_MARGIN_S` at most; then SIGKILL) and exits 0.
- A worker that exits by itself (a crash, a failed start) is not restarted: the parent drains
  the others and exits non-zero (3 when the worker failed at start-up, as one process does; 1
  otherwise), so the orchestrator sees one failed replica and replaces it, rather than a parent
  hiding a crash loop behind a half-served socket.
- A worker whose parent is gone (killed with SIGKILL) drains and exits by itself
  (:func:`_watch_parent`): no orphan holds the port.

``/metrics`` and the health probes are then per process: a request reaches whichever worker
accepted its connection, so a scrape shows that one worker's counters, histograms and drift
state. Successive scrapes of one port may reach different workers, so a counter's series jumps
between their values (``rate()`` reads the drops as resets): with several workers, ``/metrics``
tells that the port serves, not the replica's totals. Where the figures matter, run one worker
per container and scale the replicas (Prometheus scrapes each). prometheus_client's
multiprocess mode is not used: it does not cover ``Info`` (``curve_model_info``) nor the
process and GC collectors, keeps its values in files shared by every registry of a process
(each test's app has its own registry today), and must be set up before the first import.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import multiprocessing
import os
import signal
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from http import HTTPStatus
from multiprocessing.connection import wait
from types import FrameType
from typing import TYPE_CHECKING, Any, ClassVar

import uvicorn
from fastapi import FastAPI
from fastapi.responses import JSONResponse
from starlette.types import ASGIApp, Receive, Scope, Send
from uvicorn.protocols.http.flow_control import service_unavailable
from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol, RequestResponseCycle

from service.drain import Drain
from service.errors import CONCURRENCY_LIMIT, HEADERS_TOO_LARGE, problem_response
from service.settings import Settings

if TYPE_CHECKING:
    from multiprocessing.process import BaseProcess

log = logging.getLogger(__name__)

# Seconds uvicorn waits past the drain's deadline before it cancels what is left: time for the
# 503s the drain sent at its deadline to be written.
BACKSTOP_S = 1.0
# Probes that must answer however loaded the process is (the concurrency limit spares them).
EXEMPT_PATHS = frozenset({"/health/live", "/v2/health/live"})
# Seconds the parent of several workers waits past their grace and backstop before SIGKILL.
WORKER_STOP_MARGIN_S = 5.0
# How often a worker checks that its parent is alive, seconds.
PARENT_POLL_S = 0.5
STARTUP_FAILURE = 3  # uvicorn's exit status when start-up fails


@dataclass(frozen=True)
class ConnectionLimits:
    """What :class:`GuardedHttpToolsProtocol` enforces (the ``CURVE_*`` settings)."""

    read_timeout_s: float = 10.0
    max_header_bytes: int = 16_384
    retry_after_s: int = 1
    # Called with the reason of a refusal the app never sees (the concurrency limit's 503), so
    # ``curve_requests_rejected_total`` counts it like the app's own.
    on_reject: Callable[[str], None] = lambda reason: None

    @classmethod
    def from_settings(
        cls, settings: Settings, on_reject: Callable[[str], None] | None = None
    ) -> ConnectionLimits:
        limits = cls(settings.read_timeout_s, settings.max_header_bytes, settings.retry_after_s)
        return limits if on_reject is None else replace(limits, on_reject=on_reject)


def _headers_too_large(limits: ConnectionLimits, path: str) -> JSONResponse:
    detail = f"the request line and headers exceed {limits.max_header_bytes} bytes"
    return problem_response(
        HEADERS_TOO_LARGE,
        detail + " (CURVE_MAX_HEADER_BYTES)",
        path,
        headers={"Connection": "close"},
    )


def _concurrency_limited(limits: ConnectionLimits) -> ASGIApp:
    async def app(scope: Scope, receive: Receive, send: Send) -> None:
        limits.on_reject("concurrency_limit")
        response = problem_response(
            CONCURRENCY_LIMIT,
            "too many connections or requests in flight (CURVE_LIMIT_CONCURRENCY); retry",
            scope.get("path", ""),
            headers={"Retry-After": str(limits.retry_after_s), "Connection": "close"},
        )
        await response(scope, receive, send)

    return app


class GuardedHttpToolsProtocol(HttpToolsProtocol):
    """uvicorn's httptools protocol with a read timeout and a header size limit.

    The read timer starts when the connection opens (for its first request) or at the first
    byte of a later request (uvicorn's keep-alive timeout covers the idle time between
    requests), and stops once the whole request is received. Header bytes are counted from the
    parser's callbacks when the headers complete (then 431 through the app, so uvicorn's
    request cycle stays intact), and as raw bytes while they are incomplete (then 431 written
    directly and the connection closed), so one huge header costs at most one read past the
    limit.
    """

    limits: ClassVar[ConnectionLimits] = ConnectionLimits()

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._read_timer: asyncio.TimerHandle | None = None
        self._in_headers = True
        self._raw_header_bytes = self._header_bytes = 0

    # ------------------------------------------------------------------ read timeout
    def _arm_read_timer(self) -> None:
        if self._read_timer is None:
            self._read_timer = self.loop.call_later(self.limits.read_timeout_s, self._timed_out)

    def _stop_read_timer(self) -> None:
        if self._read_timer is not None:
            self._read_timer.cancel()
            self._read_timer = None

    def _timed_out(self) -> None:
        self._read_timer = None
        if not self.transport.is_closing():
            log.debug(
                "closing %s: request not received within %.1f s",
                self.client,
                self.limits.read_timeout_s,
            )
            self.transport.close()

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        self._arm_read_timer()

    def connection_lost(self, exc: Exception | None) -> None:
        self._stop_read_timer()
        super().connection_lost(exc)

    def on_message_begin(self) -> None:
        super().on_message_begin()
        self._header_bytes = 0
        self._arm_read_timer()

    def on_message_complete(self) -> None:
        super().on_message_complete()
        self._stop_read_timer()
        self._in_headers, self._raw_header_bytes = True, 0

    # ------------------------------------------------------------------ header size
    def data_received(self, data: bytes) -> None:
        if self._in_headers:
            self._raw_header_bytes += len(data)
        super().data_received(data)
        over = self._raw_header_bytes > self.limits.max_header_bytes
        if self._in_headers and over and not self.transport.is_closing():
            self._write_and_close(_headers_too_large(self.limits, ""))

    def on_url(self, url: bytes) -> None:
        super().on_url(url)
        self._header_bytes += len(url)

    def on_header(self, name: bytes, value: bytes) -> None:
        super().on_header(name, value)
        self._header_bytes += len(name) + len(value) + 4  # ": " and CRLF

    def on_headers_complete(self) -> None:
        self._in_headers = False
        if self._header_bytes <= self.limits.max_header_bytes:
            super().on_headers_complete()
            return
        # uvicorn picks ``self.app`` for the request (queued with it when pipelined).
        self.app = _headers_too_large(self.limits, self.url.decode("latin-1").split("?")[0])
        try:
            super().on_headers_complete()
        finally:
            self.app = self.config.loaded_app

    def _write_and_close(self, response: JSONResponse) -> None:
        """Write a whole response outside any request cycle (the headers never completed)."""
        status = HTTPStatus(response.status_code)
        head = [f"HTTP/1.1 {status.value} {status.phrase}\r\n".encode()]
        head += [name + b": " + value + b"\r\n" for name, value in response.raw_headers]
        self.transport.write(b"".join(head) + b"\r\n" + response.body)
        self.transport.close()

    # ------------------------------------------------------------------ concurrency limit
    def _start_asgi_task(self, cycle: RequestResponseCycle, app: Any) -> None:
        if app is service_unavailable:  # uvicorn's text/plain 503 for limit_concurrency
            exempt = cycle.scope.get("path") in EXEMPT_PATHS
            app = self.config.loaded_app if exempt else _concurrency_limited(self.limits)
        super()._start_asgi_task(cycle, app)


def protocol_class(limits: ConnectionLimits) -> type[GuardedHttpToolsProtocol]:
    """The protocol uvicorn instantiates per connection, bound to ``limits``."""
    return type("GuardedHttpToolsProtocol", (GuardedHttpToolsProtocol,), {"limits": limits})


class DrainingServer(uvicorn.Server):
    """uvicorn's server, with :class:`Drain` started by the signal and begun at shutdown.

    ``handle_exit`` runs in the signal handler: it only flips the drain's flag (readiness 503
    and no new session from this moment). ``shutdown`` runs on the event loop when uvicorn's
    main loop sees the signal (within 0.1 s): it sets the drain's deadline, then lets uvicorn
    do its lame duck, stop accepting, and wait for the connections to finish.
    """

    def __init__(self, config: uvicorn.Config, drain: Drain, grace_s: float) -> None:
        super().__init__(config)
        self.drain, self.grace_s = drain, grace_s

    def handle_exit(self, sig: int, frame: FrameType | None) -> None:
        self.drain.signal()
        super().handle_exit(sig, frame)

    async def shutdown(self, sockets: list[socket.socket] | None = None) -> None:
        self.drain.begin(self.grace_s)
        await super().shutdown(sockets)


def _rejection_counter(app: FastAPI) -> Callable[[str], None] | None:
    metrics = getattr(app.state, "metrics", None)
    if metrics is None:  # an app without the service's metrics (the benchmarks' echo app)
        return None
    return lambda reason: metrics.rejected.labels(reason=reason).inc()


def uvicorn_config(app: FastAPI, settings: Settings) -> uvicorn.Config:
    """uvicorn's configuration from the settings: limits, timeouts, lame duck and backstop."""
    return uvicorn.Config(
        app,
        host=settings.host,
        port=settings.port,
        log_level=settings.log_level,
        access_log=settings.access_log,
        http=protocol_class(ConnectionLimits.from_settings(settings, _rejection_counter(app))),
        timeout_keep_alive=settings.keep_alive_s,
        limit_concurrency=settings.limit_concurrency or None,
        timeout_lame_duck=settings.shutdown_lame_duck_s,
        # Counted by uvicorn from the end of the lame duck; the drain answers everything by
        # the grace, so this only cancels what a client is too slow to read.
        timeout_graceful_shutdown=settings.shutdown_grace_s  # type: ignore[arg-type]
        - settings.shutdown_lame_duck_s
        + BACKSTOP_S,
    )


def serve(app: FastAPI, settings: Settings) -> int:
    """Run ``app`` until SIGTERM or SIGINT, then drain; the exit status (3: start-up failed)."""
    server = DrainingServer(
        uvicorn_config(app, settings), app.state.drain, settings.shutdown_grace_s
    )
    server.run()
    return 0 if server.started else STARTUP_FAILURE


def serve_workers(settings: Settings) -> int:
    """Run ``settings.workers`` worker processes on one socket until SIGTERM or SIGINT; the exit
    status (0 after a signal, 3 if a worker failed at start-up, 1 if one exited by itself)."""
    # uvicorn's own binding (SO_REUSEADDR, IPv6 hosts, the "running on" line), inheritable.
    config = uvicorn.Config(
        "service.main:create_app",
        host=settings.host,
        port=settings.port,
        log_level=settings.log_level,
    )
    sock = config.bind_socket()
    context = multiprocessing.get_context("spawn")
    level = logging.getLogger().getEffectiveLevel()
    workers = [
        context.Process(
            target=_run_worker,
            args=(settings, sock, os.getpid(), level),
            name=f"curve-worker-{k}",
        )
        for k in range(settings.workers)
    ]
    signals: list[int] = []

    def forward(sig: int, frame: FrameType | None) -> None:
        # The first signal drains every worker at once; a second SIGINT makes them quit.
        if not signals:
            _kill_all(workers, signal.SIGTERM)
        elif sig == signal.SIGINT:
            _kill_all(workers, signal.SIGINT)
        signals.append(sig)

    previous = {sig: signal.signal(sig, forward) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        with sock:  # closed once the workers hold it: a port nobody accepts on refuses
            for worker in workers:
                worker.start()  # the socket is passed to the child by the time this returns
        log.info("started %d workers, pids %s", len(workers), [w.pid for w in workers])
        status = _supervise(workers, signals)
        # Again after a signal: a worker started after it has not had it yet (twice is harmless).
        _kill_all(workers, signal.SIGTERM)
        _join_all(workers, settings.shutdown_grace_s + BACKSTOP_S + WORKER_STOP_MARGIN_S)
        return status
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _supervise(workers: list[BaseProcess], signals: list[int]) -> int:
    """Wait until a signal comes (0) or a worker exits by itself (1, or 3 if it failed to start)."""
    while not signals:
        wait([w.sentinel for w in workers], timeout=0.5)
        for worker in workers:
            if worker.exitcode is not None and not signals:
                log.error(
                    "worker %s (pid %s) exited with %s: stopping the others",
                    worker.name,
                    worker.pid,
                    worker.exitcode,
                )
                return STARTUP_FAILURE if worker.exitcode == STARTUP_FAILURE else 1
    return 0


def _kill_all(workers: list[BaseProcess], sig: int) -> None:
    for worker in workers:
        if worker.pid is not None and worker.exitcode is None:
            with contextlib.suppress(ProcessLookupError):  # exited since (not yet reaped)
                os.kill(worker.pid, sig)  # by PID: only the processes this parent started


def _join_all(workers: list[BaseProcess], timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    for worker in workers:
        if worker.pid is None:  # never started: the start itself failed
            continue
        worker.join(max(0.0, deadline - time.monotonic()))
        if worker.exitcode is None:
            log.error("worker %s (pid %s) did not stop in time: SIGKILL", worker.name, worker.pid)
            worker.kill()
            worker.join()


def _run_worker(settings: Settings, sock: socket.socket, parent_pid: int, level: int) -> None:
    """One worker process: its own app (model, inference thread, metrics) on the shared socket."""
    from curve_core.cli import LOG_FORMAT
    from service.main import create_app  # here: the parent never builds an app

    logging.basicConfig(level=level, format=LOG_FORMAT)
    threading.Thread(target=_watch_parent, args=(parent_pid,), daemon=True).start()
    app = create_app(settings)
    server = DrainingServer(
        uvicorn_config(app, settings), app.state.drain, settings.shutdown_grace_s
    )
    server.run(sockets=[sock])
    raise SystemExit(0 if server.started else STARTUP_FAILURE)


def _watch_parent(parent_pid: int) -> None:
    """SIGTERM this worker (a drain, then exit) once its parent is gone."""
    while os.getppid() == parent_pid:
        time.sleep(PARENT_POLL_S)
    log.warning("parent %d is gone: draining", parent_pid)
    os.kill(os.getpid(), signal.SIGTERM)
