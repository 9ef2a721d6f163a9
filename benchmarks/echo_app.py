"""The framework ceiling: the same request parsing and response shape as the service, no model.

    uvicorn benchmarks.echo_app:app --port 8201

It keeps a frame counter per session (so ``window`` is filled in as the service would) and
answers a constant prediction; there is no queue, no store lock, no metrics.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import FastAPI, Query, Response

from service.deps import SessionId
from service.schemas.common import FrameIn, ModelRef, WindowInfo
from service.schemas.sessions import FrameResponse

WINDOW = 10
app = FastAPI(title="echo (benchmark ceiling)")
_frames: dict[str, int] = {}


@app.post("/v1/sessions/{session_id}/frames", response_model=FrameResponse)
async def post_frame(
    session_id: SessionId,
    frame: FrameIn,
    include_graph: Annotated[bool, Query()] = True,
) -> FrameResponse:
    held = min(_frames.get(session_id, 0) + 1, WINDOW)
    _frames[session_id] = held
    return FrameResponse(
        session_id=session_id,
        frame_index=frame.frame_index,
        window=WindowInfo(capacity=WINDOW, frames=held, complete=held == WINDOW),
        collision_probability=0.5,
        uncertainty=0.25,
        shift_score=1.0,
        uncertain=False,
        graph=None,
        model=ModelRef(name="echo", version="0"),
    )


@app.delete("/v1/sessions/{session_id}", status_code=204, response_class=Response)
async def delete_session(session_id: SessionId) -> Response:
    _frames.pop(session_id, None)
    return Response(status_code=204)


@app.get("/health/ready")
async def ready() -> dict[str, str]:
    return {"status": "ready"}
