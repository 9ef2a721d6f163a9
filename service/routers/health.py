"""Liveness (the process answers) and readiness (model loaded, store reachable, not draining)."""

from __future__ import annotations

import logging

from fastapi import APIRouter, Request

from service.errors import NotLive, NotReady
from service.routers.responses import problems
from service.schemas.health import Liveness, Readiness

router = APIRouter(prefix="/health", tags=["health"])
log = logging.getLogger(__name__)


async def readiness_checks(request: Request) -> dict[str, bool]:
    """``{"model": loaded and running, "store": reachable}`` (shared with ``/v2/health/ready``).

    Raises:
        NotReady: the process is draining (SIGTERM): whatever the checks say, a load balancer
            must stop sending it work, at once.
    """
    drain = getattr(request.app.state, "drain", None)
    if drain is not None and drain.draining:
        raise NotReady(
            "shutting down (SIGTERM): finishing the requests in flight",
            extensions={"draining": True},
        )
    engine = getattr(request.app.state, "engine", None)
    store = getattr(request.app.state, "store", None)
    checks = {"model": engine is not None and engine.running, "store": False}
    if store is not None:
        try:
            checks["store"] = await store.ping()
        except Exception:  # an unreachable store is "not ready", never a 500
            log.exception("session store ping failed")
    return checks


@router.get(
    "/live",
    response_model=Liveness,
    summary="The process is up and its inference worker alive",
    responses=problems(503),
)
async def live(request: Request) -> Liveness:
    """503 once the started worker has stopped (a restart is the fix), so probes see it."""
    engine = getattr(request.app.state, "engine", None)
    if engine is not None and not engine.running:
        raise NotLive("the inference worker has stopped")
    return Liveness()


@router.get(
    "/ready",
    response_model=Readiness,
    summary="Model loaded and session store reachable",
    responses=problems(503),
)
async def ready(request: Request) -> Readiness:
    checks = await readiness_checks(request)
    if not all(checks.values()):
        failing = ", ".join(name for name, ok in checks.items() if not ok)
        raise NotReady(f"not ready: {failing}", extensions={"checks": checks})
    return Readiness(checks=checks)
