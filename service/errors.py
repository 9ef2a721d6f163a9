"""``application/problem+json`` errors (RFC 9457): one machine-readable ``type`` per class.

Everything a route, a dependency, the store or the engine refuses is a :class:`ServiceError`
subclass; the handlers here turn those, FastAPI's validation errors, Starlette's HTTP errors and
anything unexpected into problem documents. A client never sees a stack trace.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass
from http import HTTPStatus
from typing import Any, ClassVar

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

PROBLEM_MEDIA_TYPE = "application/problem+json"
PROBLEM_TYPE_PREFIX = "urn:curve:problem:"
log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ProblemKind:
    """One error class: its ``type`` URI suffix, fixed ``title`` and HTTP status."""

    slug: str
    title: str
    status: int

    @property
    def type(self) -> str:
        return PROBLEM_TYPE_PREFIX + self.slug


INVALID_INPUT = ProblemKind("invalid-input", "Invalid input", 422)
BAD_REQUEST = ProblemKind("bad-request", "Malformed request", 400)
NOT_FOUND = ProblemKind("not-found", "Not found", 404)
SESSION_NOT_FOUND = ProblemKind("session-not-found", "Unknown session", 404)
MODEL_NOT_FOUND = ProblemKind("model-not-found", "Unknown model or version", 404)
METHOD_NOT_ALLOWED = ProblemKind("method-not-allowed", "Method not allowed", 405)
FRAME_OUT_OF_ORDER = ProblemKind("frame-out-of-order", "Frame out of order", 409)
PAYLOAD_TOO_LARGE = ProblemKind("payload-too-large", "Request body too large", 413)
UNAUTHORIZED = ProblemKind("unauthorized", "Missing or invalid API key", 401)
SESSION_BUSY = ProblemKind("session-busy", "Too many pending requests for this session", 429)
TENANT_QUOTA = ProblemKind("tenant-quota", "Tenant session quota reached", 429)
OVERLOADED = ProblemKind("overloaded", "Inference queue full", 503)
SESSION_CAPACITY = ProblemKind("session-capacity", "Session capacity reached", 503)
NOT_READY = ProblemKind("not-ready", "Service not ready", 503)
NOT_LIVE = ProblemKind("not-live", "Service not live", 503)
INFERENCE_TIMEOUT = ProblemKind("inference-timeout", "Inference took too long", 503)
SHUTTING_DOWN = ProblemKind("shutting-down", "Server shutting down", 503)
CONCURRENCY_LIMIT = ProblemKind("concurrency-limit", "Too many connections or requests", 503)
STORE_UNAVAILABLE = ProblemKind("store-unavailable", "Session store unavailable", 503)
HEADERS_TOO_LARGE = ProblemKind("headers-too-large", "Request headers too large", 431)
INTERNAL = ProblemKind("internal-error", "Internal error", 500)
HTTP_ERROR = ProblemKind("http-error", "HTTP error", 400)  # any other Starlette status

_BY_STATUS = {404: NOT_FOUND, 405: METHOD_NOT_ALLOWED, 400: BAD_REQUEST, 413: PAYLOAD_TOO_LARGE}


class ServiceError(Exception):
    """A refusal with a problem ``kind``; ``detail`` is safe to show to the client."""

    kind: ClassVar[ProblemKind] = INTERNAL

    def __init__(
        self,
        detail: str,
        *,
        headers: Mapping[str, str] | None = None,
        extensions: Mapping[str, Any] | None = None,
    ) -> None:
        super().__init__(detail)
        self.detail = detail
        self.headers = dict(headers or {})
        self.extensions = dict(extensions or {})


class InvalidInput(ServiceError):
    kind = INVALID_INPUT


class SessionNotFound(ServiceError):
    kind = SESSION_NOT_FOUND


class ModelNotFound(ServiceError):
    kind = MODEL_NOT_FOUND


class FrameOutOfOrder(ServiceError):
    kind = FRAME_OUT_OF_ORDER


class NotReady(ServiceError):
    kind = NOT_READY


class NotLive(ServiceError):
    kind = NOT_LIVE


class RetryLater(ServiceError):
    """A refusal the client may retry; carries ``Retry-After`` and a metrics ``reason``."""

    reason: ClassVar[str] = "overloaded"

    def __init__(self, detail: str, *, retry_after_s: int = 1) -> None:
        super().__init__(detail, headers={"Retry-After": str(retry_after_s)})


class SessionBusy(RetryLater):
    kind = SESSION_BUSY
    reason = "session_busy"


class TenantQuotaExceeded(RetryLater):
    """A tenant already holds ``CURVE_TENANT_MAX_SESSIONS`` sessions and asks for another.

    429, not 503: the limit is this client's own usage, not the server's state (RFC 6585 names
    quotas as a use of 429); the server serves other tenants meanwhile, so a 503 would send a
    load balancer or a client's failover after a fault that is not there. It clears when the
    tenant deletes a session or one of its sessions expires (``CURVE_SESSION_TTL_S``).
    """

    kind = TENANT_QUOTA
    reason = "tenant_quota"


class Overloaded(RetryLater):
    kind = OVERLOADED
    reason = "queue_full"


class SessionCapacityExceeded(RetryLater):
    kind = SESSION_CAPACITY
    reason = "session_capacity"


class InferenceTimeout(RetryLater):
    kind = INFERENCE_TIMEOUT
    reason = "timeout"


class StoreUnavailable(RetryLater):
    """The shared session store (Redis) failed or is unreachable; stateless ``/v1/predict``
    keeps working meanwhile, and sessions do again once it answers (no restart).

    A read, an admission or a delete changed nothing. A posted frame may or may not have been
    stored (the store's reply was lost, :mod:`service.store.redis`): the client retries the same
    frame, and a 409 whose ``last_frame_index`` is that frame's index says it had been."""

    kind = STORE_UNAVAILABLE
    reason = "store_unavailable"


class ShuttingDown(RetryLater):
    """The process is draining (SIGTERM): a new session, or a request still unanswered at the
    end of ``CURVE_SHUTDOWN_GRACE_S``; another instance (or this one, restarted) can take it."""

    kind = SHUTTING_DOWN
    reason = "shutting_down"


def problem_response(
    kind: ProblemKind,
    detail: str,
    instance: str,
    *,
    status: int | None = None,
    headers: Mapping[str, str] | None = None,
    extensions: Mapping[str, Any] | None = None,
) -> JSONResponse:
    """An RFC 9457 document: ``type``, ``title``, ``status``, ``detail``, ``instance``."""
    status = status or kind.status
    body = {
        "type": kind.type,
        "title": kind.title,
        "status": status,
        "detail": detail,
        "instance": instance,
        **(extensions or {}),
    }
    return JSONResponse(body, status_code=status, headers=headers, media_type=PROBLEM_MEDIA_TYPE)


def _field_errors(exc: RequestValidationError) -> list[dict[str, Any]]:
    # Only location, message and error type: pydantic's ``input``/``ctx`` may hold the very
    # values that were refused (NaN, huge strings), which must not be echoed back.
    return [
        {
            "loc": [str(part) for part in err.get("loc", ())],
            "msg": err.get("msg", ""),
            "type": err.get("type", ""),
        }
        for err in exc.errors()
    ]


async def _service_error(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, ServiceError)
    metrics = getattr(request.app.state, "metrics", None)
    if isinstance(exc, RetryLater) and metrics is not None:
        metrics.rejected.labels(reason=exc.reason).inc()
    return problem_response(
        exc.kind, exc.detail, request.url.path, headers=exc.headers, extensions=exc.extensions
    )


async def _validation_error(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, RequestValidationError)
    errors = _field_errors(exc)
    first = errors[0] if errors else {"loc": [], "msg": "invalid request"}
    detail = f"{'.'.join(first['loc'])}: {first['msg']}" if first["loc"] else first["msg"]
    # A body that is not JSON at all is malformed (400); JSON of the wrong shape is invalid (422).
    malformed = any(e.get("type") == "json_invalid" for e in exc.errors())
    kind = BAD_REQUEST if malformed else INVALID_INPUT
    return problem_response(kind, detail, request.url.path, extensions={"errors": errors})


async def _http_error(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, StarletteHTTPException)
    kind = _BY_STATUS.get(exc.status_code, HTTP_ERROR)
    try:
        phrase = HTTPStatus(exc.status_code).phrase
    except ValueError:
        phrase = "HTTP error"
    detail = exc.detail if isinstance(exc.detail, str) else phrase
    return problem_response(
        kind, detail, request.url.path, status=exc.status_code, headers=exc.headers
    )


async def _unexpected_error(request: Request, exc: Exception) -> JSONResponse:
    log.exception("unhandled error on %s %s", request.method, request.url.path, exc_info=exc)
    return problem_response(INTERNAL, "the server failed to answer; see its log", request.url.path)


def install_error_handlers(app: FastAPI) -> None:
    app.add_exception_handler(ServiceError, _service_error)
    app.add_exception_handler(RequestValidationError, _validation_error)
    app.add_exception_handler(StarletteHTTPException, _http_error)
    app.add_exception_handler(Exception, _unexpected_error)
