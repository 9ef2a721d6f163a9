"""The app factory: middleware, routers, error handlers and the lifespan that loads the model."""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import AsyncIterator, Callable
from typing import Any

from fastapi import Depends, FastAPI
from fastapi.encoders import jsonable_encoder
from fastapi.openapi.models import OpenAPI
from fastapi.openapi.utils import get_openapi
from fastapi.routing import APIRoute
from pydantic.json_schema import models_json_schema

from service.auth import AccessPolicy
from service.deps import api_key_schemes
from service.drain import Drain
from service.engine import Engine
from service.errors import PROBLEM_MEDIA_TYPE, install_error_handlers
from service.metrics import ServiceMetrics
from service.middleware import ServiceMiddleware
from service.routers import API_ROUTERS, OPEN_ROUTERS
from service.routers.responses import BODY_MODELS
from service.settings import Settings, get_settings
from service.store import SessionStore, create_store

log = logging.getLogger(__name__)

API_VERSION = "1.0.0"
DESCRIPTION = """\
Online collision-risk inference with CURVE (uncertainty-guided sparse scene graphs).

Post a client's detections frame by frame to `/v1/sessions/{session_id}/frames`; the service keeps
a rolling window of the last T frames per session and answers with the collision probability,
the predictive uncertainty and the sparse scene graph the model reasoned over. `/v1/predict`
does the same for a window sent at once. Errors are `application/problem+json` (RFC 9457) with
a `urn:curve:problem:*` type. Configuration: `CURVE_*` environment variables.
"""
TAGS = [
    {
        "name": "sessions",
        "description": "Rolling-window sessions, one per client stream. In the terms of Triton's "
        "sequence extension: `session_id` is the sequence id, the first frame starts the "
        "sequence, `DELETE` ends it, `CURVE_SESSION_TTL_S` is the idle timeout.",
    },
    {"name": "predict", "description": "Stateless prediction over a window."},
    {"name": "model", "description": "The served checkpoint."},
    {"name": "health", "description": "Liveness and readiness probes."},
    {"name": "metrics", "description": "Prometheus exposition."},
    {
        "name": "oip",
        "description": "Open Inference Protocol (KServe / Triton v2) health and model metadata.",
    },
]


def operation_id(route: APIRoute) -> str:
    """Readable operationIds, tag then function name: ``sessions-post_frame``."""
    return f"{route.tags[0]}-{route.name}" if route.tags else route.name


async def _sweep_forever(store: SessionStore, period_s: float) -> None:
    while True:
        await asyncio.sleep(period_s)
        try:
            await store.sweep()
        except Exception as exc:  # retried at the next period; no stack trace every period
            log.warning("session sweep failed (retried in %.0f s): %r", period_s, exc)


def _body_schemas() -> dict[str, Any]:
    """The component schemas of the bodies routes parse in a dependency (``json_body``)."""
    _, schemas = models_json_schema(
        [(model, "validation") for model in BODY_MODELS.values()],
        ref_template="#/components/schemas/{model}",
    )
    return schemas.get("$defs", {})


def _openapi(app: FastAPI) -> Callable[[], dict[str, Any]]:
    """FastAPI's document, with the schemas of the bodies it does not parse itself; errors
    under problem+json only (FastAPI lists error models under ``application/json`` too)."""

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            schema = get_openapi(
                title=app.title,
                version=app.version,
                description=app.description,
                routes=app.routes,
                tags=app.openapi_tags,
            )
            components = schema.setdefault("components", {}).setdefault("schemas", {})
            for name, body_schema in _body_schemas().items():
                components.setdefault(name, body_schema)
            schema["components"]["schemas"] = dict(sorted(components.items()))
            # Through FastAPI's own model and encoder, as get_openapi's output goes.
            schema = jsonable_encoder(OpenAPI(**schema), by_alias=True, exclude_none=True)
            for operations in schema.get("paths", {}).values():
                for operation in operations.values():
                    for status, response in operation.get("responses", {}).items():
                        content = response.get("content", {})
                        if status[0] in "45" and PROBLEM_MEDIA_TYPE in content:
                            content.pop("application/json", None)
            app.openapi_schema = schema
        return app.openapi_schema

    return openapi


def create_app(
    settings: Settings | None = None, *, clock: Callable[[], float] | None = None
) -> FastAPI:
    """Build the app; the checkpoint is loaded when its lifespan starts, not here.

    Args:
        settings (Settings, optional): overrides the environment (default: ``get_settings()``).
        clock (Callable[[], float], optional): the session store's monotonic clock (tests).
    """
    settings = settings or get_settings()
    metrics = ServiceMetrics()

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        engine = await asyncio.to_thread(Engine.load, settings, metrics)
        store = create_store(
            settings,
            namespace=engine.sha256,  # verified by the engine's load
            window=engine.window,
            on_evict=lambda reason: metrics.sessions_evicted.labels(reason=reason).inc(),
            clock=clock,
        )
        await engine.start()
        period = min(30.0, max(1.0, settings.session_ttl_s / 4))
        sweeper = asyncio.create_task(_sweep_forever(store, period), name="curve-session-sweep")
        app.state.engine, app.state.store = engine, store
        log.info("serving %s %s (window %d)", engine.name, engine.version, engine.window)
        try:
            yield
        finally:
            app.state.engine = None
            sweeper.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await sweeper
            await engine.stop()
            await store.close()
            app.state.store = None

    app = FastAPI(
        title="CURVE risk service",
        version=API_VERSION,
        description=DESCRIPTION,
        openapi_tags=TAGS,
        lifespan=lifespan,
        generate_unique_id_function=operation_id,
    )
    app.openapi = _openapi(app)  # type: ignore[method-assign]
    app.state.settings, app.state.metrics = settings, metrics
    app.state.engine = app.state.store = None
    app.state.drain = drain = Drain()  # begun by the serve command on SIGTERM
    install_error_handlers(app)
    # One layer: the concurrency limit, metrics, the drain, the key (before the body is read),
    # the body (service/middleware.py has the order and why).
    app.add_middleware(
        ServiceMiddleware,
        limit=settings.limit_concurrency,
        retry_after_s=settings.retry_after_s,
        metrics=metrics,
        drain=drain,
        policy=AccessPolicy.from_settings(settings),
        max_bytes=settings.max_body_bytes,
    )
    for router in API_ROUTERS:
        app.include_router(router, dependencies=[Depends(api_key_schemes)])
    for router in OPEN_ROUTERS:
        app.include_router(router)
    return app
