"""Stateless prediction over 1..T frames."""

from __future__ import annotations

from fastapi import APIRouter

from service import use_cases
from service.deps import DeadlineDep, EngineDep, WindowBody
from service.graphs import frame_graph, window_info, window_stats
from service.routers.responses import AUTH, BODY, json_body, problems
from service.schemas.common import ModelRef
from service.schemas.predict import PredictRequest, PredictResponse

router = APIRouter(prefix="/v1", tags=["predict"])


@router.post(
    "/predict",
    response_model=PredictResponse,
    summary="Predict over a window of frames without a session",
    responses=problems(*AUTH, *BODY, 503),
    openapi_extra={"requestBody": json_body(PredictRequest)},
)
async def predict(window: WindowBody, engine: EngineDep, deadline: DeadlineDep) -> PredictResponse:
    frames = [f.to_boxes() for f in window.frames]
    result = await use_cases.predict_window(engine, frames, deadline)
    return PredictResponse(
        collision_probability=result.collision_probability,
        uncertainty=result.uncertainty,
        shift_score=result.shift_score,
        uncertain=result.uncertain,
        window=window_info(len(result.frames), engine.window),
        frames=[frame_graph(f, engine.config.anchors) for f in result.frames],
        stats=window_stats(result.frames),
        model=ModelRef(name=engine.name, version=engine.version),
    )
