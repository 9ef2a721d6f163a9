"""The service's one pure-ASGI layer around the app: the concurrency limit, HTTP metrics, the
drain's cut-off on shutdown, the API key, and the request body (413, UTF-8 only, client
disconnects), in that order for every request.

One layer rather than five: each pure-ASGI middleware adds a coroutine and a wrapper of
``send`` to every request; here one ``send`` wrapper does what each layer's did.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from service.auth import AccessPolicy
from service.drain import Drain
from service.errors import (
    BAD_REQUEST,
    CONCURRENCY_LIMIT,
    PAYLOAD_TOO_LARGE,
    ShuttingDown,
    problem_response,
)
from service.metrics import ServiceMetrics

log = logging.getLogger(__name__)


def _is_utf8(body: bytes) -> bool:
    """RFC 8259 §8.1: JSON exchanged between systems is UTF-8. Python's ``json.loads`` would
    also take UTF-16 and UTF-32 (it guesses the encoding of bytes), so the check is here.

    Without a byte-order mark, UTF-16/32 JSON is ASCII bytes and NULs, valid UTF-8 byte-wise;
    but a raw NUL is never valid JSON (inside a string it must be escaped), so it is refused.
    """
    if b"\x00" in body:
        return False
    if body.isascii():  # the usual body: no copy, no decode
        return True
    try:
        body.decode("utf-8")
    except UnicodeDecodeError:
        return False
    return True


# Probes that must answer however loaded the process is (the concurrency limit spares them).
EXEMPT_PATHS = frozenset({"/health/live", "/v2/health/live"})
CONNECTION_CLOSE = (b"connection", b"close")


class ServiceMiddleware:
    """Every HTTP request, in this order:

    1. **Concurrency:** past ``limit`` requests in flight, 503 ``concurrency-limit``. It bounds
       the bodies held in memory to ``limit`` times ``max_bytes``. Open connections do not count
       (an idle one costs a descriptor, bounded by ``CURVE_MAX_CONNECTIONS``), so a flood of
       idle connections cannot lock requests out. Liveness is exempt: a busy process is alive,
       and its probe must not get it restarted. These refusals are counted by
       ``curve_rejected_total``, not in the HTTP histogram.
    2. **Metrics:** ``curve_http_request_duration_seconds{route, method, status}``, ``route``
       the matched route's template, never the raw path (bounded labels).
    3. **Drain:** the request runs under a cut-off (an ``asyncio.timeout``) that :class:`Drain`
       moves to its deadline when the shutdown begins; one still unanswered then gets 503
       ``shutting-down`` (without it, uvicorn cancels what is left at its graceful-shutdown
       timeout and the client gets a text/plain 500). An answer that has started is never cut
       off; once draining, every answer closes its connection.
    4. **API key:** :meth:`AccessPolicy.admit` sets the tenant, or answers 401 (400 for two
       credentials), before the body is read.
    5. **Body:** read up front and replayed to the app, refused with 413 over ``max_bytes``
       (declared by Content-Length or streamed) and with 400 ``bad-request`` when not UTF-8.
       While the app works, a disconnect from the client cancels it: nobody would receive the
       answer, so its queued inference job is skipped and its frame is not applied (the use
       case stores a frame only once its whole step is done).
    """

    def __init__(
        self,
        app: ASGIApp,
        *,
        limit: int,
        retry_after_s: int,
        metrics: ServiceMetrics,
        drain: Drain,
        policy: AccessPolicy,
        max_bytes: int,
    ) -> None:
        self.app, self.limit, self.retry_after_s = app, limit, retry_after_s
        self.metrics, self.drain, self.policy, self.max_bytes = metrics, drain, policy, max_bytes
        self.in_flight = 0

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        if not self.limit or scope.get("path") in EXEMPT_PATHS:
            await self._observed(scope, receive, send)
            return
        if self.in_flight >= self.limit:
            await self._over_limit(scope, receive, send)
            return
        self.in_flight += 1
        try:
            await self._observed(scope, receive, send)
        finally:
            self.in_flight -= 1

    async def _observed(self, scope: Scope, receive: Receive, send: Send) -> None:
        """Steps 2-5, with the one ``send`` wrapper: the status for the metrics, the drain's
        release and ``Connection: close`` at the answer's start, and whether it started."""
        metrics, drain = self.metrics, self.drain
        started_at, status, responding = time.perf_counter(), NO_RESPONSE, False
        cutoff: asyncio.Timeout | None = None

        async def send_once(message: Message) -> None:
            nonlocal status, responding
            if message["type"] == "http.response.start":
                status, responding = str(message["status"]), True
                if cutoff is not None:
                    drain.release(cutoff)
                if drain.draining:
                    message = _closing(message)
            await send(message)

        metrics.in_flight.inc()
        try:
            try:
                async with asyncio.timeout_at(drain.deadline) as cutoff:
                    drain.track(cutoff)
                    try:
                        await self._admitted(scope, receive, send_once, lambda: responding)
                    finally:
                        drain.release(cutoff)
            except TimeoutError:
                if not cutoff.expired():
                    raise
                if not responding:  # else the answer was cut while being written
                    await self._shutting_down(scope, receive, send_once)
        except Exception:
            status = "500"
            raise
        finally:
            metrics.in_flight.dec()
            template = getattr(scope.get("route"), "path", None) or "unmatched"
            method = scope.get("method", "")
            metrics.http_duration.labels(
                route=template, method=method if method in METHODS else "other", status=status
            ).observe(time.perf_counter() - started_at)

    async def _admitted(
        self, scope: Scope, receive: Receive, send: Send, responding: Callable[[], bool]
    ) -> None:
        """Steps 4-5: the key, the body, then the app until it answers or the client leaves."""
        refusal = self.policy.admit(scope)
        if refusal is not None:
            await refusal(scope, receive, send)
            return
        declared = dict(scope.get("headers") or []).get(b"content-length")
        if declared is not None and declared.isdigit() and int(declared) > self.max_bytes:
            await self._too_large(scope, receive, send)
            return
        chunks, size, more = [], 0, True
        while more:
            message = await receive()
            if message["type"] != "http.request":  # the client went away
                return
            chunk = message.get("body", b"")
            size += len(chunk)
            if size > self.max_bytes:
                await self._too_large(scope, receive, send)
                return
            chunks.append(chunk)
            more = message.get("more_body", False)
        body, replayed = b"".join(chunks), False
        if not _is_utf8(body):
            detail = "the body is not UTF-8 (JSON between systems is UTF-8 only, RFC 8259)"
            await problem_response(BAD_REQUEST, detail, scope.get("path", ""))(scope, receive, send)
            return

        async def replay() -> Message:
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()

        await self._run_until_disconnect(scope, replay, receive, send, responding)

    async def _run_until_disconnect(
        self,
        scope: Scope,
        replay: Receive,
        receive: Receive,
        send: Send,
        responding: Callable[[], bool],
    ) -> None:
        """Run the app; the client's disconnect before the answer starts cuts it off at once.

        With the body read, the server's next message can only be ``http.disconnect`` (uvicorn
        also sends it once the response is complete, hence ``responding``). The cut-off is an
        ``asyncio.timeout`` moved to now: the app's task is cancelled at its current await
        (the session lock, the inference queue) and nothing else's cancellation is mistaken
        for it.
        """
        try:
            async with asyncio.timeout(None) as cutoff:
                watcher = asyncio.create_task(_cut_off_on_disconnect(receive, cutoff, responding))
                try:
                    await self.app(scope, replay, send)
                finally:
                    watcher.cancel()
        except TimeoutError:
            if not cutoff.expired():
                raise
            log.debug("client went away before its answer: %s cancelled", scope.get("path"))

    async def _over_limit(self, scope: Scope, receive: Receive, send: Send) -> None:
        self.metrics.rejected.labels(reason="concurrency_limit").inc()
        response = problem_response(
            CONCURRENCY_LIMIT,
            f"more than {self.limit} requests in flight (CURVE_LIMIT_CONCURRENCY); retry",
            scope.get("path", ""),
            headers={"Retry-After": str(self.retry_after_s)},
        )
        await response(scope, receive, send)

    async def _too_large(self, scope: Scope, receive: Receive, send: Send) -> None:
        response = problem_response(
            PAYLOAD_TOO_LARGE,
            f"the request body exceeds {self.max_bytes} bytes (CURVE_MAX_BODY_BYTES)",
            scope.get("path", ""),
            headers={"Connection": "close"},
        )
        await response(scope, receive, send)

    async def _shutting_down(self, scope: Scope, receive: Receive, send: Send) -> None:
        self.metrics.rejected.labels(reason=ShuttingDown.reason).inc()
        response = problem_response(
            ShuttingDown.kind,
            "the server is shutting down and did not answer within CURVE_SHUTDOWN_GRACE_S; "
            "retry (another instance, or this one restarted, takes it)",
            scope.get("path", ""),
            headers={"Retry-After": str(self.retry_after_s), "Connection": "close"},
        )
        await response(scope, receive, send)


async def _cut_off_on_disconnect(
    receive: Receive, cutoff: asyncio.Timeout, responding: Callable[[], bool]
) -> None:
    message = await receive()
    if message["type"] == "http.disconnect" and not responding():
        cutoff.reschedule(asyncio.get_running_loop().time())


def _closing(start: Message) -> Message:
    """``start`` with ``Connection: close`` (the server then closes after the answer)."""
    headers = list(start.get("headers", []))
    if not any(
        name.lower() == b"connection" and b"close" in value.lower() for name, value in headers
    ):
        headers.append(CONNECTION_CLOSE)
    return {**start, "headers": headers}


# Label values stay bounded: any other method token is "other"; a request that ended with no
# response at all (the client went away mid-body) is "499", as nginx logs it, not a 500.
METHODS = frozenset({"GET", "HEAD", "POST", "PUT", "PATCH", "DELETE", "OPTIONS"})
NO_RESPONSE = "499"
