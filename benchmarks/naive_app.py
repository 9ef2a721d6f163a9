"""The naive baseline: a plain FastAPI handler that recomputes the whole window every frame.

    CURVE_CHECKPOINT=weights/curve-v3 uvicorn benchmarks.naive_app:app --port 8202

What a user would write first: a dict of each session's last T frames (their features), and a
plain ``def`` handler (FastAPI runs it in its thread pool) that runs the full model forward
over the window, with no cached per-frame encodings, no batching, no limits and no metrics.
"""

from __future__ import annotations

import os
import threading
from typing import Annotated

import numpy as np
import torch
from fastapi import FastAPI, Query, Response

from curve_core.batching import pad_features
from curve_core.checkpoint import load_checkpoint
from curve_core.features import box_features
from service.deps import SessionId
from service.schemas.common import FrameIn, ModelRef, WindowInfo
from service.schemas.sessions import FrameResponse
from service.settings import DEFAULT_CHECKPOINT

torch.set_num_threads(1)
checkpoint = load_checkpoint(os.environ.get("CURVE_CHECKPOINT", DEFAULT_CHECKPOINT))
model, config = checkpoint.model.eval(), checkpoint.config
app = FastAPI(title="naive (benchmark baseline)")
_windows: dict[str, list[np.ndarray]] = {}
_lock = threading.Lock()  # the model is not re-entrant across the pool's threads


@app.post("/v1/sessions/{session_id}/frames", response_model=FrameResponse)
def post_frame(
    session_id: SessionId,
    frame: FrameIn,
    include_graph: Annotated[bool, Query()] = True,
) -> FrameResponse:
    features = box_features(frame.to_boxes(), config.anchors)
    with _lock:
        window = [*_windows.get(session_id, []), features][-config.window :]
        _windows[session_id] = window
        x, node_mask = pad_features(window)  # (T, N, 15), (T, N)
        with torch.inference_mode():
            output, _ = model(
                x[None], node_mask[None], torch.ones(1, len(window), dtype=torch.bool)
            )
    held = len(window)
    return FrameResponse(
        session_id=session_id,
        frame_index=frame.frame_index,
        window=WindowInfo(capacity=config.window, frames=held, complete=held == config.window),
        collision_probability=float(output.prediction.probability[0]),
        uncertainty=float(output.prediction.uncertainty[0]),
        shift_score=None if output.prediction.shift is None else float(output.prediction.shift[0]),
        uncertain=False,
        graph=None,
        model=ModelRef(name=checkpoint.name, version=checkpoint.version),
    )


@app.delete("/v1/sessions/{session_id}", status_code=204, response_class=Response)
def delete_session(session_id: SessionId) -> Response:
    with _lock:
        _windows.pop(session_id, None)
    return Response(status_code=204)


@app.get("/health/ready")
def ready() -> dict[str, str]:
    return {"status": "ready"}
