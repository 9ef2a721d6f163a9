"""One router per resource, collected here (``API_ROUTERS`` behind the API key; ``/ui`` is static
files whose script calls ``/v1`` with the user's key)."""

from __future__ import annotations

from service.routers import browse, health, metrics, model, oip, predict, sessions, ui

API_ROUTERS = (browse.router, sessions.router, predict.router, model.router, oip.models_router)
OPEN_ROUTERS = (health.router, oip.router, metrics.router, ui.router)
