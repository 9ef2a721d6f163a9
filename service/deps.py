"""Dependencies, defined once and used through ``Annotated`` aliases.

Every dependency is ``async def``: FastAPI runs a plain ``def`` dependency in its thread pool,
a thread hand-off per request each (measured: the largest item of the per-frame profile).
"""

from __future__ import annotations

import asyncio
from typing import Annotated

from fastapi import Depends, Header, Path, Request, Security
from fastapi.security import APIKeyHeader, HTTPAuthorizationCredentials, HTTPBearer

from service.engine import Engine
from service.errors import NotReady
from service.metrics import ServiceMetrics
from service.settings import Settings
from service.store.base import SessionStore, TenantStore

SESSION_ID_PATTERN = r"^[A-Za-z0-9._:-]{1,128}$"


async def get_settings(request: Request) -> Settings:
    """The app's settings (``create_app``'s argument, else the environment's); tests may
    override this dependency."""
    return request.app.state.settings


SettingsDep = Annotated[Settings, Depends(get_settings)]


async def get_deadline(
    request: Request,
    settings: SettingsDep,
    x_request_timeout: Annotated[
        float | None,
        Header(gt=0, description="seconds this request may take; shortens CURVE_REQUEST_TIMEOUT_S"),
    ] = None,
) -> float:
    """The request's deadline on the event loop's clock (``asyncio.timeout_at``)."""
    budget = settings.request_timeout_s
    if x_request_timeout is not None:
        budget = min(budget, x_request_timeout)
    return asyncio.get_running_loop().time() + budget


DeadlineDep = Annotated[float, Depends(get_deadline)]


async def get_engine(request: Request) -> Engine:
    engine: Engine | None = getattr(request.app.state, "engine", None)
    if engine is None or not engine.running:
        raise NotReady("the model is not loaded")
    return engine


async def get_store(request: Request) -> SessionStore:
    """The request's tenant's view of the session store."""
    store: SessionStore | None = getattr(request.app.state, "store", None)
    if store is None:
        raise NotReady("the session store is not open")
    return TenantStore(store, request.state.tenant)


async def get_metrics(request: Request) -> ServiceMetrics:
    return request.app.state.metrics


EngineDep = Annotated[Engine, Depends(get_engine)]
StoreDep = Annotated[SessionStore, Depends(get_store)]
MetricsDep = Annotated[ServiceMetrics, Depends(get_metrics)]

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

_api_key_header = APIKeyHeader(
    name="X-API-Key", auto_error=False, description="one of CURVE_API_KEYS (when set)"
)
_bearer = HTTPBearer(auto_error=False, description="one of CURVE_API_KEYS (when set)")


async def api_key_schemes(
    api_key: Annotated[str | None, Security(_api_key_header)],
    bearer: Annotated[HTTPAuthorizationCredentials | None, Security(_bearer)],
) -> None:
    """Declares the two ways to send a key in the OpenAPI document. The check itself is
    :class:`service.auth.ApiKeyMiddleware`'s, before the body is read."""
