"""Browsing sessions: the caller's tenant's sessions, and the risk over a session's window.

What the session viewer (``/ui``) reads, besides a session's graphs; like every ``/v1`` route,
behind the API key, and a tenant sees only its own sessions (the store view is the tenant's).
"""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query

from service.deps import EngineDep, SessionId, StoreDep
from service.errors import SessionNotFound
from service.graphs import window_info
from service.routers.responses import AUTH, problems
from service.schemas.browse import (
    FramePrediction,
    SessionList,
    SessionPredictions,
    SessionSummary,
)

router = APIRouter(prefix="/v1/sessions", tags=["sessions"])

MAX_LISTED = 1000


@router.get(
    "",
    response_model=SessionList,
    summary="The caller's sessions, most recently posted first",
    responses=problems(*AUTH, 422, 503),
)
async def list_sessions(
    store: StoreDep,
    limit: Annotated[int, Query(ge=1, le=MAX_LISTED, description="most sessions listed")] = 100,
) -> SessionList:
    now = store.now()
    found = await store.recent("", limit)
    return SessionList(
        sessions=[SessionSummary(session_id=k, idle_s=max(0.0, now - t)) for k, t in found],
        limit=limit,
    )


@router.get(
    "/{session_id}/predictions",
    response_model=SessionPredictions,
    summary="What each frame of a session's window was answered",
    responses=problems(*AUTH, 404, 422, 503),
)
async def get_predictions(
    session_id: SessionId, engine: EngineDep, store: StoreDep
) -> SessionPredictions:
    state = await store.get(session_id)
    if state is None:
        raise SessionNotFound(f"no session {session_id!r} (never created, deleted or expired)")
    return SessionPredictions(
        session_id=session_id,
        window=window_info(len(state.frames), engine.window),
        predictions=[
            FramePrediction(
                frame_index=p.frame_index,
                collision_probability=p.collision_probability,
                uncertainty=p.uncertainty,
                uncertain=p.uncertain,
            )
            for p in state.predictions
        ],
    )
