"""Prometheus exposition of this app's registry."""

from __future__ import annotations

from fastapi import APIRouter, Request, Response
from prometheus_client import CONTENT_TYPE_LATEST, generate_latest

from service.deps import MetricsDep

router = APIRouter(tags=["metrics"])


@router.get(
    "/metrics",
    response_class=Response,
    summary="Prometheus metrics",
    responses={200: {"content": {CONTENT_TYPE_LATEST: {"schema": {"type": "string"}}}}},
)
async def metrics(request: Request, registry: MetricsDep) -> Response:
    store = getattr(request.app.state, "store", None)
    if store is not None:  # refresh at scrape time: expire idle sessions, count the rest
        await store.sweep()
        registry.sessions_active.set(await store.count())
    engine = getattr(request.app.state, "engine", None)
    if engine is not None:
        engine.monitor.drift.refresh()
    return Response(generate_latest(registry.registry), media_type=CONTENT_TYPE_LATEST)
