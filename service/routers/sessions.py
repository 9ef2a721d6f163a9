"""Sessions: post frames into a rolling window; read a session, its graphs; delete it."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Response, status

from service import use_cases
from service.deps import EngineDep, FrameBody, FrameContextDep, SessionId, StoreDep
from service.errors import SessionNotFound
from service.graphs import frame_graph, window_info, window_stats
from service.routers.frame_route import FrameRoute
from service.routers.responses import AUTH, BODY, json_body, problems
from service.schemas.common import FrameIn, ModelRef
from service.schemas.sessions import FrameResponse, SessionGraph, SessionInfo
from service.store.base import SessionState

router = APIRouter(prefix="/v1/sessions", tags=["sessions"])


async def _existing(store: StoreDep, session_id: str) -> SessionState:
    state = await store.get(session_id)
    if state is None:
        raise SessionNotFound(f"no session {session_id!r} (never created, deleted or expired)")
    return state


async def post_frame(
    session_id: SessionId,
    frame: FrameBody,
    context: FrameContextDep,
    include_graph: Annotated[bool, Query(description="false omits the graph")] = True,
) -> FrameResponse:
    """The first frame creates the session; later ones need a higher ``frame_index``.

    While the server drains (SIGTERM), existing sessions are served and a new one is 503.
    """
    engine = context.engine
    prediction = await use_cases.post_frame(
        context.store, engine, session_id, frame.to_boxes(), context.deadline, context.drain
    )
    return FrameResponse(
        session_id=session_id,
        frame_index=prediction.last.frame_index,
        window=window_info(len(prediction.frames), engine.window),
        collision_probability=prediction.collision_probability,
        uncertainty=prediction.uncertainty,
        shift_score=prediction.shift_score,
        uncertain=prediction.uncertain,
        graph=frame_graph(prediction.last, engine.config.anchors) if include_graph else None,
        model=ModelRef(name=engine.name, version=engine.version),
    )


# The hot route: FrameRoute answers its plainly valid requests without the dependency solver.
router.add_api_route(
    "/{session_id}/frames",
    post_frame,
    methods=["POST"],
    response_model=FrameResponse,
    summary="Post one frame; get the window's prediction",
    responses=problems(*AUTH, *BODY, 409, 429, 503),
    openapi_extra={"requestBody": json_body(FrameIn)},
    route_class_override=FrameRoute,
)


@router.get(
    "/{session_id}",
    response_model=SessionInfo,
    summary="A session's window and latest prediction",
    responses=problems(*AUTH, 404, 422, 503),
)
async def get_session(session_id: SessionId, engine: EngineDep, store: StoreDep) -> SessionInfo:
    state = await _existing(store, session_id)
    return SessionInfo(
        session_id=session_id,
        window=window_info(len(state.frames), engine.window),
        last_frame_index=state.last_frame_index,
        collision_probability=state.collision_probability,
        uncertainty=state.uncertainty,
        uncertain=state.uncertain,
    )


@router.get(
    "/{session_id}/graph",
    response_model=SessionGraph,
    summary="The sparse graphs of a session's window, with statistics",
    responses=problems(*AUTH, 404, 422, 503),
)
async def get_graph(session_id: SessionId, engine: EngineDep, store: StoreDep) -> SessionGraph:
    state = await _existing(store, session_id)
    return SessionGraph(
        session_id=session_id,
        window=window_info(len(state.frames), engine.window),
        frames=[frame_graph(f, engine.config.anchors) for f in state.frames],
        stats=window_stats(state.frames),
    )


@router.delete(
    "/{session_id}",
    status_code=status.HTTP_204_NO_CONTENT,
    response_class=Response,
    summary="End a session",
    responses=problems(*AUTH, 404, 422, 429, 503),
)
async def delete_session(session_id: SessionId, store: StoreDep) -> Response:
    async with store.lock(session_id):
        if not await store.delete(session_id):
            raise SessionNotFound(f"no session {session_id!r}")
    return Response(status_code=status.HTTP_204_NO_CONTENT)
