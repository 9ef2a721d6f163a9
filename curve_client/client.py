"""``CurveClient`` and ``AsyncCurveClient``: the service's API as Python methods (httpx).

    with CurveClient("http://127.0.0.1:8000", api_key="...") as client:
        answer = client.post_frame("car-42", {"frame_index": 0, "image": {...}, "detections": []})
        print(answer.collision_probability, answer.uncertainty)

Results are typed (:mod:`curve_client.results`); a refusal raises
:class:`~curve_client.errors.ProblemError`; 429 and 503 are retried as
:class:`~curve_client.retry.RetryPolicy` says, and a failed connection by httpx's transport.
Network failures other than a refused connection are httpx's exceptions (``httpx.HTTPError``).
"""

from __future__ import annotations

import asyncio
import random
import time
from collections.abc import Mapping, Sequence
from types import TracebackType
from typing import Any, Self, TypeVar

import httpx

from curve_client import calls
from curve_client.calls import Call, Request, Wait
from curve_client.results import (
    FrameResponse,
    ModelInfo,
    PredictResponse,
    SessionGraph,
    SessionInfo,
    SessionList,
    SessionPredictions,
)
from curve_client.retry import RetryPolicy

T = TypeVar("T")
DEFAULT_URL = "http://127.0.0.1:8000"
# Above the server's own deadline (CURVE_REQUEST_TIMEOUT_S, 10 s by default), so that its 503
# arrives before the client gives up on the connection.
DEFAULT_TIMEOUT_S = 15.0


def _headers(api_key: str | None, headers: Mapping[str, str] | None) -> dict[str, str]:
    out = dict(headers or {})
    if api_key:
        out["X-API-Key"] = api_key
    return out


class _Calls:
    """The calls of both clients, with the options they share (see :class:`CurveClient`)."""

    def __init__(
        self,
        request_timeout: float | None,
        include_graph: bool,
        retry: RetryPolicy,
        seed: int | None,
    ) -> None:
        if request_timeout is not None and request_timeout <= 0:
            raise ValueError("request_timeout must be > 0 seconds")
        self.request_timeout, self.include_graph, self.retry = request_timeout, include_graph, retry
        self.rng = random.Random(seed)

    def _timeout(self, given: float | None) -> float | None:
        return self.request_timeout if given is None else given

    def post_frame(
        self,
        session_id: str,
        frame: Mapping[str, Any],
        include_graph: bool | None,
        request_timeout: float | None,
    ) -> Call[FrameResponse]:
        graph = self.include_graph if include_graph is None else include_graph
        timeout = self._timeout(request_timeout)
        return calls.post_frame(session_id, frame, graph, timeout, self.retry, self.rng)

    def predict(
        self, frames: Sequence[Mapping[str, Any]], request_timeout: float | None
    ) -> Call[PredictResponse]:
        return calls.predict(frames, self._timeout(request_timeout), self.retry, self.rng)

    def session(self, session_id: str) -> Call[SessionInfo]:
        return calls.get(calls.SESSION, self.retry, self.rng, session_id)

    def graph(self, session_id: str) -> Call[SessionGraph]:
        return calls.get(calls.GRAPH, self.retry, self.rng, session_id)

    def delete(self, session_id: str, missing_ok: bool) -> Call[bool]:
        return calls.delete(session_id, missing_ok, self.retry, self.rng)

    def model(self) -> Call[ModelInfo]:
        return calls.get(calls.MODEL, self.retry, self.rng, None)

    def sessions(self, limit: int) -> Call[SessionList]:
        return calls.get(calls.SESSIONS, self.retry, self.rng, None, {"limit": str(limit)})

    def predictions(self, session_id: str) -> Call[SessionPredictions]:
        return calls.get(calls.PREDICTIONS, self.retry, self.rng, session_id)


class CurveClient:
    """A synchronous client of one server.

    Args:
        base_url (str): the server (default ``http://127.0.0.1:8000``).
        api_key (str, optional): sent as ``X-API-Key`` (servers with ``CURVE_API_KEYS`` set).
        timeout (float | httpx.Timeout): httpx's timeouts, seconds (default 15).
        request_timeout (float, optional): ``X-Request-Timeout`` of frames and predictions: the
            server answers 503 ``inference-timeout`` rather than take longer (it can only shorten
            the server's own deadline); each call may give its own.
        include_graph (bool): whether a frame's answer carries its graph (default True).
        retry (RetryPolicy): retries of 429 and 503 (default: 5 tries in all).
        connect_retries (int): retries of a failed connection, by httpx's transport (default 2).
        headers (Mapping, optional): more headers for every request.
        transport (httpx.BaseTransport, optional): instead of httpx's (then ``connect_retries``
            does not apply).
        seed (int, optional): seeds the retry jitter.
    """

    def __init__(
        self,
        base_url: str = DEFAULT_URL,
        *,
        api_key: str | None = None,
        timeout: float | httpx.Timeout = DEFAULT_TIMEOUT_S,
        request_timeout: float | None = None,
        include_graph: bool = True,
        retry: RetryPolicy | None = None,
        connect_retries: int = 2,
        headers: Mapping[str, str] | None = None,
        transport: httpx.BaseTransport | None = None,
        seed: int | None = None,
    ) -> None:
        self._calls = _Calls(request_timeout, include_graph, retry or RetryPolicy(), seed)
        self.http = httpx.Client(
            base_url=base_url,
            headers=_headers(api_key, headers),
            timeout=timeout,
            transport=transport or httpx.HTTPTransport(retries=connect_retries),
        )

    def _run(self, call: Call[T]) -> T:
        try:
            step = next(call)
            while True:
                if isinstance(step, Wait):
                    time.sleep(step.seconds)
                    step = call.send(None)
                else:
                    step = call.send(self._send(step))
        except StopIteration as done:
            return done.value

    def _send(self, request: Request) -> httpx.Response:
        return self.http.request(
            request.method,
            request.path,
            params=request.params,
            json=request.json,
            headers=request.headers,
        )

    def post_frame(
        self,
        session_id: str,
        frame: Mapping[str, Any],
        *,
        include_graph: bool | None = None,
        request_timeout: float | None = None,
    ) -> FrameResponse:
        """Post one frame (an API frame object) to a session, creating it with its first frame.

        Retried after a 503, a frame the server had applied answers 409 naming that frame as
        the session's last: that is its acknowledgement, and the stored prediction is returned
        (read back from the session).
        """
        return self._run(self._calls.post_frame(session_id, frame, include_graph, request_timeout))

    def predict(
        self, frames: Sequence[Mapping[str, Any]], *, request_timeout: float | None = None
    ) -> PredictResponse:
        """Predict over 1..T frames (oldest first) without a session."""
        return self._run(self._calls.predict(frames, request_timeout))

    def session(self, session_id: str) -> SessionInfo:
        """A session's window and latest prediction."""
        return self._run(self._calls.session(session_id))

    def graph(self, session_id: str) -> SessionGraph:
        """The graphs of a session's window, oldest first, with their statistics."""
        return self._run(self._calls.graph(session_id))

    def delete(self, session_id: str, *, missing_ok: bool = False) -> bool:
        """End a session: True when deleted, False when there was none (``missing_ok``)."""
        return self._run(self._calls.delete(session_id, missing_ok))

    def model(self) -> ModelInfo:
        """The served checkpoint: name, version, sha256, window, config, reference."""
        return self._run(self._calls.model())

    def sessions(self, *, limit: int = 100) -> SessionList:
        """The tenant's live sessions, most recently posted first (at most ``limit``, 1..1000)."""
        return self._run(self._calls.sessions(limit))

    def predictions(self, session_id: str) -> SessionPredictions:
        """What each frame of a session's window was answered, oldest first."""
        return self._run(self._calls.predictions(session_id))

    def close(self) -> None:
        self.http.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        value: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.close()


class AsyncCurveClient:
    """The asyncio twin of :class:`CurveClient`: the same arguments and methods, awaited.

    ``limits`` (httpx.Limits, optional) bounds its connection pool.
    """

    def __init__(
        self,
        base_url: str = DEFAULT_URL,
        *,
        api_key: str | None = None,
        timeout: float | httpx.Timeout = DEFAULT_TIMEOUT_S,
        request_timeout: float | None = None,
        include_graph: bool = True,
        retry: RetryPolicy | None = None,
        connect_retries: int = 2,
        headers: Mapping[str, str] | None = None,
        limits: httpx.Limits | None = None,
        transport: httpx.AsyncBaseTransport | None = None,
        seed: int | None = None,
    ) -> None:
        self._calls = _Calls(request_timeout, include_graph, retry or RetryPolicy(), seed)
        if transport is None:
            transport = httpx.AsyncHTTPTransport(
                retries=connect_retries, limits=limits or httpx.Limits()
            )
        self.http = httpx.AsyncClient(
            base_url=base_url,
            headers=_headers(api_key, headers),
            timeout=timeout,
            transport=transport,
        )

    async def _run(self, call: Call[T]) -> T:
        try:
            step = next(call)
            while True:
                if isinstance(step, Wait):
                    await asyncio.sleep(step.seconds)
                    step = call.send(None)
                else:
                    step = call.send(await self._send(step))
        except StopIteration as done:
            return done.value

    async def _send(self, request: Request) -> httpx.Response:
        return await self.http.request(
            request.method,
            request.path,
            params=request.params,
            json=request.json,
            headers=request.headers,
        )

    async def post_frame(
        self,
        session_id: str,
        frame: Mapping[str, Any],
        *,
        include_graph: bool | None = None,
        request_timeout: float | None = None,
    ) -> FrameResponse:
        call = self._calls.post_frame(session_id, frame, include_graph, request_timeout)
        return await self._run(call)

    async def predict(
        self, frames: Sequence[Mapping[str, Any]], *, request_timeout: float | None = None
    ) -> PredictResponse:
        return await self._run(self._calls.predict(frames, request_timeout))

    async def session(self, session_id: str) -> SessionInfo:
        return await self._run(self._calls.session(session_id))

    async def graph(self, session_id: str) -> SessionGraph:
        return await self._run(self._calls.graph(session_id))

    async def delete(self, session_id: str, *, missing_ok: bool = False) -> bool:
        return await self._run(self._calls.delete(session_id, missing_ok))

    async def model(self) -> ModelInfo:
        return await self._run(self._calls.model())

    async def sessions(self, *, limit: int = 100) -> SessionList:
        return await self._run(self._calls.sessions(limit))

    async def predictions(self, session_id: str) -> SessionPredictions:
        return await self._run(self._calls.predictions(session_id))

    async def aclose(self) -> None:
        await self.http.aclose()

    async def __aenter__(self) -> Self:
        return self

    async def __aexit__(
        self,
        kind: type[BaseException] | None,
        value: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        await self.aclose()
