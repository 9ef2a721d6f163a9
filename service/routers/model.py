"""The served checkpoint."""

from __future__ import annotations

from fastapi import APIRouter

from service.deps import EngineDep
from service.routers.responses import AUTH, problems
from service.schemas.model import ModelInfo

router = APIRouter(prefix="/v1", tags=["model"])


@router.get(
    "/model",
    response_model=ModelInfo,
    summary="Name, version, sha256, window, config and reference of the checkpoint",
    responses=problems(*AUTH, 503),
)
async def get_model(engine: EngineDep) -> ModelInfo:
    return ModelInfo(
        name=engine.name,
        version=engine.version,
        sha256=engine.sha256,
        window=engine.window,
        config=engine.config.to_dict(),
        reference=engine.reference,
    )
