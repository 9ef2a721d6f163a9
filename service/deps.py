"""Dependencies, defined once and used through ``Annotated`` aliases.

Every dependency is ``async def``: FastAPI runs a plain ``def`` dependency in its thread pool,
a thread hand-off per request each (the largest item of the per-frame profile in
BENCHMARKS.md).
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass
from typing import Annotated, Any, TypeVar

from fastapi import Depends, Header, Path, Request, Security
from fastapi.exceptions import RequestValidationError
from fastapi.security import APIKeyHeader, HTTPAuthorizationCredentials, HTTPBearer
from pydantic import ValidationError

from service.drain import Drain
from service.engine import Engine
from service.errors import InvalidInput, NotReady
from service.metrics import ServiceMetrics
from service.schemas.common import DetectionCapExceeded, FrameIn, Schema
from service.schemas.predict import PredictRequest
from service.settings import Settings
from service.store.base import SessionStore, TenantStore

SESSION_ID_PATTERN = r"^[A-Za-z0-9._:-]{1,128}$"
BodyT = TypeVar("BodyT", bound=Schema)


async def app_settings(request: Request) -> Settings:
    """The app's settings: ``create_app``'s argument, else the environment's, read once by
    :func:`service.settings.get_settings` (tests may override this dependency)."""
    return request.app.state.settings


SettingsDep = Annotated[Settings, Depends(app_settings)]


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


def _body_errors(exc: ValidationError) -> list[dict[str, Any]]:
    """pydantic's errors located as FastAPI locates a body's (``("body", ...)``)."""
    return [{**err, "loc": ("body", *err["loc"])} for err in exc.errors(include_url=False)]


async def _parse_body(request: Request, model: type[BodyT]) -> BodyT:
    """The request's JSON body as ``model``, parsed and validated in one pass of pydantic-core's
    JSON parser; the detection cap (``CURVE_MAX_DETECTIONS``) is checked on every frame of it
    before any detection is validated (:meth:`FrameIn._cap_before_validation`).

    FastAPI's own body parameter decodes the JSON into Python objects, then validates those,
    and a cap checked before its validation would need the JSON decoded a second time.
    """
    body = await request.body()
    if not body:
        missing = {"type": "missing", "loc": ("body",), "msg": "Field required", "input": None}
        raise RequestValidationError([missing])
    cap = request.app.state.settings.max_detections
    try:
        return model.model_validate_json(body, context={"max_detections": cap})
    except DetectionCapExceeded as exc:
        raise InvalidInput(
            f"frame {exc.frame_index or 0} has {exc.detections} detections; "
            f"at most {exc.cap} are accepted"
        ) from None
    except ValidationError as exc:
        raise RequestValidationError(_body_errors(exc)) from None


async def frame_body(request: Request) -> FrameIn:
    """The posted frame (``POST /v1/sessions/{session_id}/frames``)."""
    return await _parse_body(request, FrameIn)


async def window_body(request: Request) -> PredictRequest:
    """The posted window (``POST /v1/predict``)."""
    return await _parse_body(request, PredictRequest)


FrameBody = Annotated[FrameIn, Depends(frame_body)]
WindowBody = Annotated[PredictRequest, Depends(window_body)]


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
    :meth:`service.auth.AccessPolicy.admit`'s, before the body is read."""
