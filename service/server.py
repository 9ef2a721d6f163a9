"""The uvicorn server of ``curve serve``: connection limits, framing errors as problems, and a
drain on SIGTERM that resets nothing a client has sent.

uvicorn gives keep-alive and a graceful-shutdown timeout, but no read timeout (a connection that
never sends its request is held for good), no limit on header size (httptools took 8 MB of one
header here) and no bound on open connections; it answers a request it cannot parse with a
text/plain 400, closes a connection after a last answer at once (a TCP reset when the client is
still sending: a 413 to a client still sending its body is lost), and at shutdown closes the
listener with connections still in the kernel's accept queue and closes idle connections at once
(resets, or no answer, for requests on their way). This module adds what is missing through the
``http`` protocol class uvicorn takes and the public methods of :class:`uvicorn.Server`, on the
httptools protocol (the serve extra installs it with ``uvicorn[standard]``; h11 is not used, nor
WebSockets: an ``Upgrade`` request is served as plain HTTP):

- :class:`GuardedHttpToolsProtocol`: ``CURVE_READ_TIMEOUT_S`` (a request's headers and body must
  arrive in time, else the connection is closed), ``CURVE_MAX_HEADER_BYTES`` (431 problem+json),
  a 400 ``bad-request`` problem for any request the parser refuses (framing: Content-Length and
  Transfer-Encoding, chunk sizes; an unknown method, an HTTP/2 preface), ``CURVE_MAX_CONNECTIONS``
  (:class:`ConnectionPool`: past it, the connection that has waited longest for a request is
  closed, so idle connections can never lock a request out) and a lingering close after a last
  answer (:class:`LingeringTransport`);
- the concurrency limit counts requests in flight, not connections
  (:class:`service.middleware.ServiceMiddleware`);
- :class:`DrainingServer`: on SIGTERM, :class:`service.drain.Drain` starts at once (readiness
  503, no new session, every answer closes its connection); the listener stays open for
  ``CURVE_SHUTDOWN_LAME_DUCK_S``, then :func:`close_listeners` closes it without resetting a
  connection the kernel completed (new handshakes are refused first, those under way finish, and
  the accept queue is served); a connection with no request in progress gets
  :data:`DRAIN_IDLE_S` for a request already on its way. Every request is answered by
  ``CURVE_SHUTDOWN_GRACE_S`` after the signal (:class:`service.middleware.ServiceMiddleware`);
  uvicorn's own timeout is a backstop after it.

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
import ctypes
import logging
import multiprocessing
import os
import signal
import socket
import sys
import threading
import time
from collections import OrderedDict
from collections.abc import Awaitable, Callable, Iterator
from dataclasses import dataclass, replace
from http import HTTPStatus
from multiprocessing.connection import wait
from types import FrameType
from typing import TYPE_CHECKING, Any, ClassVar

import uvicorn
from fastapi import FastAPI
from fastapi.responses import JSONResponse
from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol

from service.drain import Drain
from service.errors import BAD_REQUEST, HEADERS_TOO_LARGE, problem_response
from service.settings import Settings

if TYPE_CHECKING:
    from multiprocessing.process import BaseProcess

log = logging.getLogger(__name__)

# Seconds uvicorn waits past the drain's deadline before it cancels what is left: time for the
# 503s the drain sent at its deadline to be written.
BACKSTOP_S = 1.0
# After a last answer, how long the rest of what the client sends is read and dropped while
# waiting for it to close: a client reads a small answer in a round trip, and one that keeps
# sending does not hold the connection for longer.
LINGER_S = 2.0
# At the listener's close, how long a connection with no request in progress (just accepted, or
# idle between keep-alive requests) waits for a request already on its way: it is answered, and
# its connection closed after. Most of a round trip on a loaded host, not more.
DRAIN_IDLE_S = 1.0
# After new handshakes are refused, how long those under way get to reach the accept queue (one
# round trip within the data centre; the loop keeps accepting meanwhile).
HANDSHAKE_SETTLE_S = 0.05
# File descriptors the process needs besides client connections and the session store's: the
# checkpoint, logs, the event loop's own, the interpreter's.
FD_RESERVE = 256
# Seconds the parent of several workers waits past their grace and backstop before SIGKILL.
WORKER_STOP_MARGIN_S = 5.0
# How often a worker checks that its parent is alive, seconds.
PARENT_POLL_S = 0.5
STARTUP_FAILURE = 3  # uvicorn's exit status when start-up fails
INVALID_SETTINGS = 2  # what `curve serve` exits with for any setting it refuses


@dataclass(frozen=True)
class ConnectionLimits:
    """What :class:`GuardedHttpToolsProtocol` enforces (the ``CURVE_*`` settings)."""

    read_timeout_s: float = 10.0
    max_header_bytes: int = 16_384
    max_connections: int = 4096
    # Called for each connection closed to stay within ``max_connections``, so
    # ``curve_connections_evicted_total`` counts what the app never sees.
    on_evict: Callable[[], None] = lambda: None

    @classmethod
    def from_settings(
        cls, settings: Settings, on_evict: Callable[[], None] | None = None
    ) -> ConnectionLimits:
        limits = cls(settings.read_timeout_s, settings.max_header_bytes, settings.max_connections)
        return limits if on_evict is None else replace(limits, on_evict=on_evict)


class ConnectionPool:
    """The open connections of one server, and those waiting for a request, longest first.

    A connection waits from its opening, and again from each complete answer, until the headers
    of its next request are in; while the app handles that request it is busy. Past
    ``max_connections``, the connection that has waited longest is closed: a flood of idle or
    silent connections (no key needed to open one) only ever closes its own oldest members,
    while a client that keeps sending requests stays near the end of the line. When every other
    connection is busy, the new one is the one closed (busy ones are bounded by the concurrency
    limit, below this one).
    """

    def __init__(self, max_connections: int, on_evict: Callable[[], None] = lambda: None) -> None:
        self.max_connections, self._on_evict = max_connections, on_evict
        self._open: set[GuardedHttpToolsProtocol] = set()
        self._waiting: OrderedDict[GuardedHttpToolsProtocol, None] = OrderedDict()

    def __len__(self) -> int:
        return len(self._open)

    def opened(self, connection: GuardedHttpToolsProtocol) -> None:
        self._open.add(connection)
        self.waiting(connection)
        while len(self._open) > self.max_connections and self._waiting:
            oldest, _ = self._waiting.popitem(last=False)
            self._open.discard(oldest)
            self._on_evict()
            oldest.evict()

    def waiting(self, connection: GuardedHttpToolsProtocol) -> None:
        if connection in self._open:
            self._waiting[connection] = None
            self._waiting.move_to_end(connection)

    def busy(self, connection: GuardedHttpToolsProtocol) -> None:
        self._waiting.pop(connection, None)

    def closing(self, connection: GuardedHttpToolsProtocol) -> None:
        """The connection has had its last answer: the first to go if room is needed."""
        if connection in self._open:
            self._waiting[connection] = None
            self._waiting.move_to_end(connection, last=False)

    def closed(self, connection: GuardedHttpToolsProtocol) -> None:
        self._open.discard(connection)
        self._waiting.pop(connection, None)


class LingeringTransport:
    """A connection's transport whose ``close`` lingers (RFC 9112 §9.6, as nginx and Apache do).

    Closing a socket that still has unread bytes makes the kernel send a reset, which can
    destroy the answer just written before the client reads it: a 413 or a 503 to a client still
    sending its body, a last answer to a client that sent one more request. So ``close`` sends
    FIN after what is buffered, drops what the client still sends (:attr:`lingering`: the
    protocol no longer parses it, writes are dropped) and closes when the client does, or after
    ``linger_s``. Everything else is the wrapped transport's.
    """

    def __init__(
        self,
        transport: asyncio.Transport,
        loop: asyncio.AbstractEventLoop,
        linger_s: float,
        on_linger: Callable[[], None],
    ) -> None:
        self._transport, self._loop = transport, loop
        self._linger_s, self._on_linger = linger_s, on_linger
        self._timer: asyncio.TimerHandle | None = None
        self.lingering = False

    def close(self) -> None:
        if self.lingering or self._transport.is_closing():
            return
        self.lingering = True
        self._on_linger()
        if not self._transport.can_write_eof():  # TLS has no half-close
            self._transport.close()
            return
        self._transport.write_eof()
        self._transport.resume_reading()  # the client's EOF must be seen
        self._timer = self._loop.call_later(self._linger_s, self._transport.close)

    def stop_lingering(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None

    def is_closing(self) -> bool:
        return self.lingering or self._transport.is_closing()

    def write(self, data: bytes | bytearray | memoryview) -> None:
        if not self.lingering:
            self._transport.write(data)

    def writelines(self, list_of_data: Any) -> None:
        if not self.lingering:
            self._transport.writelines(list_of_data)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._transport, name)


def _headers_too_large(limits: ConnectionLimits, path: str) -> JSONResponse:
    detail = f"the request line and headers exceed {limits.max_header_bytes} bytes"
    return problem_response(
        HEADERS_TOO_LARGE,
        detail + " (CURVE_MAX_HEADER_BYTES)",
        path,
        headers={"Connection": "close"},
    )


def _malformed() -> JSONResponse:
    detail = (
        "the request is not HTTP/1.1 this server can parse (its framing: Content-Length, "
        "Transfer-Encoding, chunk sizes; its method, target or version); the connection is closed"
    )
    return problem_response(BAD_REQUEST, detail, "", headers={"Connection": "close"})


class GuardedHttpToolsProtocol(HttpToolsProtocol):
    """uvicorn's httptools protocol with a read timeout, a header size limit, problem+json for
    what it cannot parse, a bound on open connections, a lingering close, and a drain.

    The read timer starts when the connection opens (for its first request) or at the first
    byte of a later request (uvicorn's keep-alive timeout covers the idle time between
    requests), and stops once the whole request is received. Header bytes are counted from the
    parser's callbacks when the headers complete (then 431 through the app, so uvicorn's
    request cycle stays intact), and as raw bytes while they are incomplete (then 431 written
    directly and the connection closed), so one huge header costs at most one read past the
    limit. Closes that follow an answer linger; an idle connection (the keep-alive timeout, the
    drain, the connection bound) and a slow one (the read timeout) are closed at once: there is
    no answer of theirs to protect.
    """

    limits: ClassVar[ConnectionLimits] = ConnectionLimits()
    pool: ClassVar[ConnectionPool] = ConnectionPool(ConnectionLimits().max_connections)

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._read_timer: asyncio.TimerHandle | None = None
        self._drain_timer: asyncio.TimerHandle | None = None
        self._in_headers = True
        self._receiving = False  # a request has begun and its headers are not all in
        self._shut_down = False
        self._raw_header_bytes = self._header_bytes = 0
        self._socket: asyncio.Transport | None = None  # what the lingering transport wraps

    # ------------------------------------------------------------------ the connection
    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        self._socket = transport
        super().connection_made(
            LingeringTransport(transport, self.loop, LINGER_S, self._lingering)  # type: ignore[arg-type]
        )
        self.pool.opened(self)
        if not transport.is_closing():  # not itself the one closed to make room
            self._arm_read_timer()

    def connection_lost(self, exc: Exception | None) -> None:
        self._stop_read_timer()
        self._cancel_drain_timer()
        self.pool.closed(self)
        self.transport.stop_lingering()  # type: ignore[attr-defined]
        super().connection_lost(exc)

    def _close_now(self) -> None:
        """Close without lingering: no answer of this connection's is there to protect."""
        self._stop_read_timer()
        if self._socket is not None and not self._socket.is_closing():
            self._socket.close()

    def _lingering(self) -> None:
        self._stop_read_timer()
        self.pool.closing(self)

    def evict(self) -> None:
        """Closed by :class:`ConnectionPool` to make room (it has waited longest)."""
        log.debug("closing %s: CURVE_MAX_CONNECTIONS reached, waited longest", self.client)
        self._close_now()

    def timeout_keep_alive_handler(self) -> None:
        self._close_now()

    def _idle(self) -> bool:
        return not self._receiving and (self.cycle is None or self.cycle.response_complete)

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
        log.debug(
            "closing %s: request not received within %.1f s",
            self.client,
            self.limits.read_timeout_s,
        )
        self._close_now()

    def on_message_begin(self) -> None:
        super().on_message_begin()
        self._header_bytes, self._receiving = 0, True
        self._cancel_drain_timer()
        self._arm_read_timer()

    def on_message_complete(self) -> None:
        super().on_message_complete()
        self._stop_read_timer()
        self._in_headers, self._raw_header_bytes = True, 0

    def on_response_complete(self) -> None:
        super().on_response_complete()
        if self.transport.is_closing() or not self.cycle.response_complete:  # a pipelined one
            return
        self.pool.waiting(self)
        if self._shut_down:
            self._wait_for_a_request()

    # ------------------------------------------------------------------ parsing
    def data_received(self, data: bytes) -> None:
        if self.transport.lingering:  # type: ignore[attr-defined]
            return  # after the last answer: read and dropped until the client closes
        if self._in_headers:
            self._raw_header_bytes += len(data)
        super().data_received(data)
        over = self._raw_header_bytes > self.limits.max_header_bytes
        if self._in_headers and over and not self.transport.is_closing():
            self._write_and_close(_headers_too_large(self.limits, ""))

    def send_400_response(self, msg: str) -> None:
        """What uvicorn calls when the parser refuses the bytes: a problem, not text/plain."""
        self._write_and_close(_malformed())

    def on_url(self, url: bytes) -> None:
        super().on_url(url)
        self._header_bytes += len(url)

    def on_header(self, name: bytes, value: bytes) -> None:
        super().on_header(name, value)
        self._header_bytes += len(name) + len(value) + 4  # ": " and CRLF

    def on_headers_complete(self) -> None:
        self._in_headers = self._receiving = False
        self.pool.busy(self)
        if self._header_bytes > self.limits.max_header_bytes:
            # uvicorn picks ``self.app`` for the request (queued with it when pipelined).
            self.app = _headers_too_large(self.limits, self.url.decode("latin-1").split("?")[0])
        try:
            super().on_headers_complete()
        finally:
            self.app = self.config.loaded_app
        if self.parser.should_upgrade() and self.cycle is not None:
            # No protocol to switch to (WebSocket, h2c): answered as HTTP/1.1, then closed, since
            # the parser reads nothing more on a connection that asked to upgrade.
            self.cycle.keep_alive = False

    def _write_and_close(self, response: JSONResponse) -> None:
        """Write a whole response outside any request cycle (the headers never completed)."""
        status = HTTPStatus(response.status_code)
        head = [f"HTTP/1.1 {status.value} {status.phrase}\r\n".encode()]
        head += [name + b": " + value + b"\r\n" for name, value in response.raw_headers]
        self.transport.write(b"".join(head) + b"\r\n" + response.body)
        self.transport.close()

    # ------------------------------------------------------------------ drain
    def shutdown(self) -> None:
        """The listener is closed: a request in progress is answered, and its connection closed
        after; an idle connection gets :data:`DRAIN_IDLE_S` for a request already on its way."""
        self._shut_down = True
        if self.cycle is not None and not self.cycle.response_complete:
            super().shutdown()  # uvicorn's: no keep-alive after the answer in progress
        elif not self._receiving:
            self._wait_for_a_request()

    def _wait_for_a_request(self) -> None:
        if self._drain_timer is None:
            self._drain_timer = self.loop.call_later(DRAIN_IDLE_S, self._close_if_idle)

    def _cancel_drain_timer(self) -> None:
        if self._drain_timer is not None:
            self._drain_timer.cancel()
            self._drain_timer = None

    def _close_if_idle(self) -> None:
        self._drain_timer = None
        if self._idle():
            self._close_now()


def protocol_class(limits: ConnectionLimits) -> type[GuardedHttpToolsProtocol]:
    """The protocol uvicorn instantiates per connection, bound to ``limits`` and a pool of its
    own (one per server)."""
    pool = ConnectionPool(limits.max_connections, limits.on_evict)
    namespace = {"limits": limits, "pool": pool}
    return type("GuardedHttpToolsProtocol", (GuardedHttpToolsProtocol,), namespace)


# ---------------------------------------------------------------------- closing the listener
class _SockFilter(ctypes.Structure):
    _fields_ = [
        ("code", ctypes.c_uint16),
        ("jt", ctypes.c_uint8),
        ("jf", ctypes.c_uint8),
        ("k", ctypes.c_uint32),
    ]


class _SockFprog(ctypes.Structure):
    _fields_ = [("len", ctypes.c_uint16), ("filter", ctypes.POINTER(_SockFilter))]


SO_ATTACH_FILTER = 26  # Linux <asm-generic/socket.h>
# A classic BPF socket filter, run on each segment that reaches the listening socket from its TCP
# header on: drop those with SYN set and ACK clear (a new handshake), keep the rest (the ACKs that
# complete handshakes under way). A dropped SYN is retried by the client, and refused once the
# listener is gone: that connection was never made, so it has sent nothing.
_DROP_NEW_HANDSHAKES = (
    (0x30, 0, 0, 13),  # ldb [13]: the TCP flags
    (0x54, 0, 0, 0x12),  # and #(SYN | ACK)
    (0x15, 0, 1, 0x02),  # jeq #SYN: the next (drop), else skip it (keep)
    (0x06, 0, 0, 0),  # ret #0: drop
    (0x06, 0, 0, 0xFFFFFFFF),  # ret #-1: keep all of it
)


def refuse_new_handshakes(sock: socket.socket) -> bool:
    """Make the kernel drop new connection attempts to ``sock`` (Linux, TCP); False elsewhere."""
    if not sys.platform.startswith("linux") or sock.family not in (
        socket.AF_INET,
        socket.AF_INET6,
    ):
        return False
    program = (_SockFilter * len(_DROP_NEW_HANDSHAKES))(
        *(_SockFilter(*op) for op in _DROP_NEW_HANDSHAKES)
    )
    fprog = _SockFprog(len(program), ctypes.cast(program, ctypes.POINTER(_SockFilter)))
    try:
        sock.setsockopt(socket.SOL_SOCKET, SO_ATTACH_FILTER, bytes(fprog))  # the kernel copies it
    except OSError as exc:
        log.debug("cannot refuse new handshakes on %s: %s", sock, exc)
        return False
    return True


def _queued(sock: socket.socket) -> Iterator[socket.socket]:
    """The connections waiting in ``sock``'s accept queue (it is non-blocking)."""
    while True:
        try:
            connection, _ = sock.accept()
        except (BlockingIOError, InterruptedError):
            return
        except OSError as exc:  # out of descriptors: what is left is reset, as before
            log.warning("accepting the rest of the queue at the listener's close failed: %s", exc)
            return
        yield connection


async def close_listeners(
    servers: list[Any], accept: Callable[[socket.socket], Awaitable[None]]
) -> int:
    """Close ``servers``' listening sockets without resetting a connection the kernel completed;
    the number of connections ``accept`` took from the queue here.

    Closing a listening socket resets every connection in its accept queue, though their
    clients have seen the handshake complete and may have sent their request. So new handshakes
    are refused first (:func:`refuse_new_handshakes`), those under way are let finish, the loop
    stops accepting, and what is queued then is accepted here before the last descriptor of the
    socket (a duplicate held for this) closes. Without the filter (not Linux) a handshake that
    completes in the microseconds between the last accept and the close is still reset.
    """
    held = [listener.dup() for server in servers for listener in server.sockets or ()]
    for sock in held:
        sock.setblocking(False)
        refuse_new_handshakes(sock)
    if held:
        await asyncio.sleep(HANDSHAKE_SETTLE_S)
    for server in servers:
        server.close()  # the loop stops accepting; ``held`` keeps each socket listening
    taken = 0
    for sock in held:
        with sock:
            for connection in _queued(sock):
                await accept(connection)
                taken += 1
    return taken


class DrainingServer(uvicorn.Server):
    """uvicorn's server, with :class:`Drain` started by the signal and its own lame duck.

    ``handle_exit`` runs in the signal handler: it only flips the drain's flag (readiness 503,
    no new session, every answer closes its connection, from this moment). ``shutdown`` runs on
    the event loop when uvicorn's main loop sees the signal (within 0.1 s): it sets the drain's
    deadline, keeps accepting until ``lame_duck_s`` after the signal, closes the listeners with
    :func:`close_listeners`, then lets uvicorn close idle connections (through
    :meth:`GuardedHttpToolsProtocol.shutdown`) and wait for the rest. uvicorn's own lame duck
    is off: it would close the listeners itself.
    """

    def __init__(
        self, config: uvicorn.Config, drain: Drain, grace_s: float, lame_duck_s: float
    ) -> None:
        super().__init__(config)
        self.drain, self.grace_s, self.lame_duck_s = drain, grace_s, lame_duck_s

    def handle_exit(self, sig: int, frame: FrameType | None) -> None:
        self.drain.signal()
        super().handle_exit(sig, frame)

    async def shutdown(self, sockets: list[socket.socket] | None = None) -> None:
        self.drain.begin(self.grace_s)
        await self._lame_duck()
        taken = await close_listeners(self.servers, self._accept)
        if taken:
            log.info("listener closed: %d queued connection(s) taken to be answered", taken)
        await super().shutdown(sockets)

    async def _lame_duck(self) -> None:
        end = time.monotonic() + self.lame_duck_s - self.drain.since_signal()
        tick = 0
        while time.monotonic() < end and not self.force_exit:
            await self.on_tick(tick)  # keeps the Date header current, as uvicorn's lame duck
            tick += 1
            await asyncio.sleep(0.1)

    async def _accept(self, connection: socket.socket) -> None:
        config, state = self.config, self.server_state

        def protocol() -> asyncio.Protocol:
            return config.http_protocol_class(  # type: ignore[call-arg]
                config=config, server_state=state, app_state=self.lifespan.state
            )

        try:
            await asyncio.get_running_loop().connect_accepted_socket(protocol, connection)
        except OSError as exc:  # the client gave up meanwhile
            log.debug("a connection taken from the accept queue failed: %s", exc)
            connection.close()


def _eviction_counter(app: FastAPI) -> Callable[[], None] | None:
    metrics = getattr(app.state, "metrics", None)
    if metrics is None:  # an app without the service's metrics (the benchmarks' echo app)
        return None
    return metrics.connections_evicted.inc


def uvicorn_config(app: FastAPI, settings: Settings) -> uvicorn.Config:
    """uvicorn's configuration from the settings: limits, timeouts and backstop."""
    return uvicorn.Config(
        app,
        host=settings.host,
        port=settings.port,
        log_level=settings.log_level,
        access_log=settings.access_log,
        http=protocol_class(ConnectionLimits.from_settings(settings, _eviction_counter(app))),
        ws="none",  # no WebSocket route; an upgrade would leave this protocol's limits behind
        timeout_keep_alive=settings.keep_alive_s,
        timeout_lame_duck=0,  # DrainingServer's own, which ends in close_listeners
        # Counted by uvicorn from the end of the lame duck; the drain answers everything by
        # the grace, so this only cancels what a client is too slow to read.
        timeout_graceful_shutdown=settings.shutdown_grace_s  # type: ignore[arg-type]
        - settings.shutdown_lame_duck_s
        + BACKSTOP_S,
    )


def open_files_needed(settings: Settings) -> int:
    """Descriptors the limits can take: every connection, a session-store connection for each
    request in flight (at most one per connection), and :data:`FD_RESERVE`."""
    in_flight = min(
        settings.limit_concurrency or settings.max_connections, settings.max_connections
    )
    return settings.max_connections + in_flight + FD_RESERVE


def fit_open_files(settings: Settings) -> str | None:
    """Raise the soft ``RLIMIT_NOFILE`` to :func:`open_files_needed`; why it cannot be, or None.

    Past the limit ``accept`` fails and the loop stops accepting for a second, every client
    with it; so the connection bound must fit, or start-up is refused.
    """
    try:
        import resource
    except ImportError:  # not POSIX
        return None
    needed = open_files_needed(settings)
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if soft == resource.RLIM_INFINITY or soft >= needed:
        return None
    if hard != resource.RLIM_INFINITY and hard < needed:
        return (
            f"CURVE_MAX_CONNECTIONS {settings.max_connections} and CURVE_LIMIT_CONCURRENCY "
            f"{settings.limit_concurrency} need {needed} open files, and the hard limit is "
            f"{hard} (ulimit -Hn): lower them, or raise the limit"
        )
    resource.setrlimit(resource.RLIMIT_NOFILE, (needed, hard))
    return None


def serve(app: FastAPI, settings: Settings) -> int:
    """Run ``app`` until SIGTERM or SIGINT, then drain; the exit status (3: start-up failed,
    2: the connection limits do not fit the open-files limit)."""
    if (reason := fit_open_files(settings)) is not None:
        log.error("invalid settings: %s", reason)
        return INVALID_SETTINGS
    server = DrainingServer(
        uvicorn_config(app, settings),
        app.state.drain,
        settings.shutdown_grace_s,
        settings.shutdown_lame_duck_s,
    )
    server.run()
    return 0 if server.started else STARTUP_FAILURE


def serve_workers(settings: Settings) -> int:
    """Run ``settings.workers`` worker processes on one socket until SIGTERM or SIGINT; the exit
    status (0 after a signal, 3 if a worker failed at start-up, 1 if one exited by itself, 2 if
    the connection limits do not fit the open-files limit, which the workers inherit)."""
    if (reason := fit_open_files(settings)) is not None:
        log.error("invalid settings: %s", reason)
        return INVALID_SETTINGS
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
        uvicorn_config(app, settings),
        app.state.drain,
        settings.shutdown_grace_s,
        settings.shutdown_lame_duck_s,
    )
    server.run(sockets=[sock])
    raise SystemExit(0 if server.started else STARTUP_FAILURE)


def _watch_parent(parent_pid: int) -> None:
    """SIGTERM this worker (a drain, then exit) once its parent is gone."""
    while os.getppid() == parent_pid:
        time.sleep(PARENT_POLL_S)
    log.warning("parent %d is gone: draining", parent_pid)
    os.kill(os.getpid(), signal.SIGTERM)
