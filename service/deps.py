"""Dependencies, defined once and used through ``Annotated`` aliases.

Every dependency is ``async def``: FastAPI runs a plain ``def`` dependency in its thread pool,
a thread hand-off per request each (measured: the largest item of the per-frame profile).
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass
from typing import Annotated, Any

from fastapi import Depends, Header, Path, Request, Security
from fastapi.exceptions import RequestValidationError
from fastapi.security import APIKeyHeader, HTTPAuthorizationCredentials, HTTPBearer
from pydantic import ValidationError

from service.drain import Drain
from service.engine import Engine
from service.errors import NotReady
from service.metrics import ServiceMetrics
from service.schemas.common import DetectionCapExceeded, FrameIn
from service.settings import Settings
from service.store.base import SessionStore, TenantStore

SESSION_ID_PATTERN = r"^[A-Za-z0-9._:-]{1,128}$"


async def get_settings(request: Request) -> Settings:
    """The app's settings (``create_app``'s argument, else the environment's); tests may
    override this dependency."""
    return request.app.state.settings


SettingsDep = Annotated[Settings, Depends(get_settings)]


RequestTimeout = Annotated[
    float | None,
    Header(gt=0, description="seconds this request may take; shortens CURVE_REQUEST_TIMEOUT_S"),
]


def _deadline(settings: Settings, x_request_timeout: float | None) -> float:
    budget = settings.request_timeout_s
    if x_request_timeout is not None:
        budget = min(budget, x_request_timeout)
    return asyncio.get_running_loop().time() + budget


async def get_deadline(settings: SettingsDep, x_request_timeout: RequestTimeout = None) -> float:
    """The request's deadline on the event loop's clock (``asyncio.timeout_at``)."""
    return _deadline(settings, x_request_timeout)


DeadlineDep = Annotated[float, Depends(get_deadline)]


def _engine(request: Request) -> Engine:
    engine: Engine | None = getattr(request.app.state, "engine", None)
    if engine is None or not engine.running:
        raise NotReady("the model is not loaded")
    return engine


def _store(request: Request) -> SessionStore:
    store: SessionStore | None = getattr(request.app.state, "store", None)
    if store is None:
        raise NotReady("the session store is not open")
    return TenantStore(store, request.state.tenant)


async def get_engine(request: Request) -> Engine:
    return _engine(request)


async def get_store(request: Request) -> SessionStore:
    """The request's tenant's view of the session store."""
    return _store(request)


async def get_metrics(request: Request) -> ServiceMetrics:
    return request.app.state.metrics


EngineDep = Annotated[Engine, Depends(get_engine)]
StoreDep = Annotated[SessionStore, Depends(get_store)]
MetricsDep = Annotated[ServiceMetrics, Depends(get_metrics)]


async def get_drain(request: Request) -> Drain:
    return request.app.state.drain


DrainDep = Annotated[Drain, Depends(get_drain)]


@dataclass(frozen=True)
class FrameContext:
    """What posting a frame needs: the engine, the tenant's store, the deadline, the drain."""

    engine: Engine
    store: SessionStore
    deadline: float
    drain: Drain


async def frame_context(request: Request, x_request_timeout: RequestTimeout = None) -> FrameContext:
    """:class:`FrameContext` as one dependency: FastAPI's solver costs CPU per dependency per
    request, and this is the hot route (BENCHMARKS.md)."""
    state = request.app.state
    return FrameContext(
        _engine(request), _store(request), _deadline(state.settings, x_request_timeout), state.drain
    )


FrameContextDep = Annotated[FrameContext, Depends(frame_context)]


# The detection cap, before the schema: FastAPI parses the JSON body (``request.json()``, kept on
# the request) before it solves the dependencies, and validates the body against the schema
# after them. Counting on the parsed JSON spares the validation of every detection of a frame
# that is refused anyway: 12,000 detections (636 KB) got their 422 after 184-208 ms of event
# loop, now after 12-17 ms, mostly ``json.loads`` (bounded by CURVE_MAX_BODY_BYTES).
def _check_counts(engine: Engine, frames: Any) -> None:
    for k, frame in enumerate(frames if isinstance(frames, list) else ()):
        detections = frame.get("detections") if isinstance(frame, dict) else None
        if isinstance(detections, list):
            index = frame.get("frame_index")
            engine.limits.check_count(index if type(index) is int else k, len(detections))


async def _json_body(request: Request) -> Any:
    try:
        return await request.json()
    except ValueError:  # not JSON (or not UTF-8): the route's own parse answers it
        return None


def _body_errors(exc: ValidationError) -> list[dict[str, Any]]:
    """pydantic's errors located as FastAPI locates a body's (``("body", ...)``)."""
    return [{**err, "loc": ("body", *err["loc"])} for err in exc.errors(include_url=False)]


async def frame_body(request: Request) -> FrameIn:
    """The posted frame, parsed and validated in one pass of pydantic-core's JSON parser.

    FastAPI's own body parameter decodes the JSON into Python objects, then validates those; the
    profile's share of the two together was small (BENCHMARKS.md), so this is one pass, not a
    fast path. The detection cap (``CURVE_MAX_DETECTIONS``) is checked before any detection is
    validated.
    """
    engine = _engine(request)
    body = await request.body()
    if not body:
        missing = {"type": "missing", "loc": ("body",), "msg": "Field required", "input": None}
        raise RequestValidationError([missing])
    try:
        return FrameIn.model_validate_json(
            body, context={"max_detections": engine.limits.max_detections}
        )
    except DetectionCapExceeded as exc:
        raise engine.limits.over_cap(exc.frame_index or 0, exc.detections) from None
    except ValidationError as exc:
        raise RequestValidationError(_body_errors(exc)) from None


FrameBody = Annotated[FrameIn, Depends(frame_body)]


async def cap_window_detections(request: Request, engine: EngineDep) -> None:
    """422 for a ``{"frames": [...]}`` body with a frame over the cap, before validation."""
    body = await _json_body(request)
    _check_counts(engine, body.get("frames") if isinstance(body, dict) else None)


SessionId = Annotated[
    str,
    Path(
        min_length=1,
        max_length=128,
        pattern=SESSION_ID_PATTERN,
        description="1-128 characters of [A-Za-z0-9._:-]",
        examples=["car-42"],
    ),
]

_KEY_DESCRIPTION = "one of the keys of CURVE_API_KEYS or CURVE_API_KEY_FILE (when set)"
_api_key_header = APIKeyHeader(name="X-API-Key", auto_error=False, description=_KEY_DESCRIPTION)
_bearer = HTTPBearer(auto_error=False, description=_KEY_DESCRIPTION)


async def api_key_schemes(
    api_key: Annotated[str | None, Security(_api_key_header)],
    bearer: Annotated[HTTPAuthorizationCredentials | None, Security(_bearer)],
) -> None:
    """Declares the two ways to send a key in the OpenAPI document. The check itself is
    :class:`service.auth.ApiKeyMiddleware`'s, before the body is read."""
