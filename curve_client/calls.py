"""What each client method does, written once for the sync and the async client.

A call is a generator (sans I/O): it yields a :class:`Request` to send, and gets its response
back, or a :class:`Wait`, and gets None back once the time has passed; its return value is the
method's result. :class:`~curve_client.client.CurveClient` drives it with ``httpx.Client`` and
``time.sleep``, :class:`~curve_client.client.AsyncCurveClient` with ``httpx.AsyncClient`` and
``asyncio.sleep``, so retries and the rule for a retried frame behave the same in both.
"""

from __future__ import annotations

import logging
import random
from collections.abc import Generator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar
from urllib.parse import quote

import httpx

from curve_client.errors import ProblemError, problem_error, problem_of, retry_after_s
from curve_client.results import (
    Document,
    FrameResponse,
    ModelInfo,
    PredictResponse,
    ResponseError,
    SessionGraph,
    SessionInfo,
    SessionList,
    SessionPredictions,
    decode,
)
from curve_client.retry import RetryPolicy

log = logging.getLogger("curve_client")

T = TypeVar("T")
FRAME_OUT_OF_ORDER = "urn:curve:problem:frame-out-of-order"
TIMEOUT_HEADER = "X-Request-Timeout"


@dataclass(frozen=True)
class Request:
    method: str
    path: str
    params: Mapping[str, str] | None = None
    json: Any = None
    headers: Mapping[str, str] | None = None


@dataclass(frozen=True)
class Wait:
    seconds: float


Step = Request | Wait
Call = Generator[Step, httpx.Response | None, T]


@dataclass(frozen=True)
class Route:
    """One endpoint the client calls and the document its success answers with (None: 204)."""

    method: str
    path: str  # a template: ``{session_id}`` is filled in, quoted
    result: type[Document] | None

    def request(self, session_id: str | None = None, **kwargs: Any) -> Request:
        path = self.path
        if session_id is not None:
            path = path.format(session_id=quote(session_id, safe=""))
        return Request(self.method, path, **kwargs)


POST_FRAME = Route("POST", "/v1/sessions/{session_id}/frames", FrameResponse)
SESSION = Route("GET", "/v1/sessions/{session_id}", SessionInfo)
GRAPH = Route("GET", "/v1/sessions/{session_id}/graph", SessionGraph)
DELETE = Route("DELETE", "/v1/sessions/{session_id}", None)
PREDICT = Route("POST", "/v1/predict", PredictResponse)
MODEL = Route("GET", "/v1/model", ModelInfo)
SESSIONS = Route("GET", "/v1/sessions", SessionList)
PREDICTIONS = Route("GET", "/v1/sessions/{session_id}/predictions", SessionPredictions)
ROUTES = (POST_FRAME, SESSION, GRAPH, DELETE, PREDICT, MODEL, SESSIONS, PREDICTIONS)


@dataclass(frozen=True)
class Sent:
    """The last response of a request and whether an earlier try may have been applied."""

    response: httpx.Response
    maybe_applied: bool


def send(request: Request, policy: RetryPolicy, rng: random.Random) -> Call[Sent]:
    """``request``, retried on the policy's statuses; the answer that ended it.

    A 503 does not say whether the request was applied (the store may have applied a frame and
    failed before replying), so every retry after one is marked ``maybe_applied``; a 429 is a
    refusal before anything was done.
    """
    maybe_applied = False
    for attempt in range(1, policy.attempts + 1):
        response = yield request
        assert response is not None
        status = response.status_code
        if status not in policy.statuses or attempt == policy.attempts:
            break
        retry_after = retry_after_s(response)
        if retry_after is not None and retry_after > policy.max_retry_after_s:
            break
        maybe_applied = maybe_applied or status == 503
        delay = policy.delay_s(attempt, retry_after, rng)
        log.info(
            "%s %s: %d %s, retry %d of %d in %.2f s", request.method, request.path, status,
            problem_of(response).type.rsplit(":", 1)[-1], attempt, policy.attempts - 1, delay,
        )  # fmt: skip
        yield Wait(delay)
    return Sent(response, maybe_applied)


def _json(response: httpx.Response) -> Any:
    try:
        return response.json()
    except ValueError:  # a success that is not JSON: not this API's answer
        raise ResponseError(
            f"{response.request.method} {response.request.url.path}: {response.status_code} "
            f"with a body that is not JSON ({response.headers.get('content-type')})"
        ) from None


def _result(response: httpx.Response, cls: type[T]) -> T:
    if response.is_error:
        raise problem_error(response)
    return decode(cls, _json(response))


def _timeout_header(seconds: float | None) -> dict[str, str] | None:
    return None if seconds is None else {TIMEOUT_HEADER: f"{seconds:g}"}


def get(
    route: Route,
    policy: RetryPolicy,
    rng: random.Random,
    session_id: str | None,
    params: Mapping[str, str] | None = None,
) -> Call[T]:
    data = yield from _document(route.request(session_id, params=params), policy, rng)
    return decode(route.result, data)  # type: ignore[arg-type]


def post_frame(
    session_id: str,
    frame: Mapping[str, Any],
    include_graph: bool,
    request_timeout: float | None,
    policy: RetryPolicy,
    rng: random.Random,
) -> Call[FrameResponse]:
    """Post one frame; a retried frame's 409 naming that very frame is its acknowledgement."""
    request = POST_FRAME.request(
        session_id,
        params=None if include_graph else {"include_graph": "false"},
        json=frame,
        headers=_timeout_header(request_timeout),
    )
    sent = yield from send(request, policy, rng)
    response = sent.response
    if response.status_code == 409 and sent.maybe_applied:
        refused = problem_error(response)
        index = frame["frame_index"]
        if (
            refused.type == FRAME_OUT_OF_ORDER
            and refused.extensions.get("last_frame_index") == index
        ):
            # An earlier try was applied and only its answer was lost: read back what it stored.
            return (
                yield from _stored_answer(session_id, index, include_graph, refused, policy, rng)
            )
    return _result(response, FrameResponse)


def _stored_answer(
    session_id: str,
    frame_index: int,
    include_graph: bool,
    refused: ProblemError,
    policy: RetryPolicy,
    rng: random.Random,
) -> Call[FrameResponse]:
    """The answer a frame applied by an earlier try had, read back: the session's stored
    prediction, the frame's graph and the model. If the session moved on meanwhile (another
    writer), that prediction is gone: the 409 is raised."""
    stored = yield from _document(SESSION.request(session_id), policy, rng)
    if stored.get("last_frame_index") != frame_index:
        raise refused
    graph = None
    if include_graph:
        window = yield from _document(GRAPH.request(session_id), policy, rng)
        graph = next((g for g in window["frames"] if g["frame_index"] == frame_index), None)
    model = yield from _document(MODEL.request(), policy, rng)
    log.info("frame %d of %s: applied by an earlier try (409 after a 503)", frame_index, session_id)
    # The session document holds the prediction's fields (new ones too) under the same names.
    answer = {k: v for k, v in stored.items() if k != "last_frame_index"}
    answer |= {"frame_index": frame_index, "graph": graph}
    answer["model"] = {"name": model["name"], "version": model["version"]}
    return decode(FrameResponse, answer)


def _document(request: Request, policy: RetryPolicy, rng: random.Random) -> Call[dict[str, Any]]:
    sent = yield from send(request, policy, rng)
    if sent.response.is_error:
        raise problem_error(sent.response)
    return _json(sent.response)


def predict(
    frames: Sequence[Mapping[str, Any]],
    request_timeout: float | None,
    policy: RetryPolicy,
    rng: random.Random,
) -> Call[PredictResponse]:
    request = PREDICT.request(
        json={"frames": list(frames)}, headers=_timeout_header(request_timeout)
    )
    sent = yield from send(request, policy, rng)
    return _result(sent.response, PredictResponse)


def delete(
    session_id: str, missing_ok: bool, policy: RetryPolicy, rng: random.Random
) -> Call[bool]:
    """True: deleted; False: there was no such session (with ``missing_ok``; else a 404)."""
    sent = yield from send(DELETE.request(session_id), policy, rng)
    response = sent.response
    if response.status_code == 404:
        if sent.maybe_applied:  # the try that got a 503 may have deleted it: it is gone
            return True
        if missing_ok:
            return False
    if response.is_error:
        raise problem_error(response)
    return True
