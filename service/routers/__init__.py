"""One router per resource, collected in :data:`ROUTERS` (``/v1`` ones behind the API key)."""

from __future__ import annotations

from service.routers import health, metrics, model, oip, predict, sessions

API_ROUTERS = (sessions.router, predict.router, model.router, oip.models_router)
OPEN_ROUTERS = (health.router, oip.router, metrics.router)
