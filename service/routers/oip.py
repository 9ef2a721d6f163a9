"""Open Inference Protocol aliases: the health and model-metadata paths that KServe, Triton and
Seldon serve (``/v2/...``), so their probes and tooling work unchanged. Inference itself stays on
the ``/v1`` session API (a stateful, JSON-frame contract that OIP tensors do not carry)."""

from __future__ import annotations

from fastapi import APIRouter, Request

from curve_core.graph import EDGE_DTYPE
from service.deps import EngineDep
from service.engine import Engine
from service.errors import ModelNotFound, NotReady
from service.routers.health import live, readiness_checks
from service.routers.responses import AUTH, problems
from service.schemas.oip import (
    ModelMetadata,
    ModelReady,
    ServerLive,
    ServerMetadata,
    ServerReady,
    TensorMetadata,
)

# Server health and metadata stay open like /health; model metadata sits behind the API key
# like /v1/model.
router = APIRouter(prefix="/v2", tags=["oip"])
models_router = APIRouter(prefix="/v2/models", tags=["oip"])
SERVER_NAME = "curve-risk-service"
PLATFORM = "pytorch"


@router.get("", response_model=ServerMetadata, summary="OIP server metadata")
async def server_metadata(request: Request) -> ServerMetadata:
    return ServerMetadata(name=SERVER_NAME, version=request.app.version, extensions=[])


@router.get(
    "/health/live", response_model=ServerLive, summary="OIP liveness", responses=problems(503)
)
async def server_live(request: Request) -> ServerLive:
    await live(request)  # the same check as /health/live
    return ServerLive(live=True)


@router.get(
    "/health/ready", response_model=ServerReady, summary="OIP readiness", responses=problems(503)
)
async def server_ready(request: Request) -> ServerReady:
    checks = await readiness_checks(request)
    if not all(checks.values()):
        raise NotReady("not ready", extensions={"checks": checks})
    return ServerReady(ready=True)


def _check_model(engine: Engine, name: str, version: str | None) -> None:
    if name != engine.name or version not in (None, engine.version):
        raise ModelNotFound(
            f"this server serves {engine.name} version {engine.version}, "
            f"not {name}{'' if version is None else ' version ' + version}"
        )


# A frame's edges as the wire has them (``GraphEdge``, one ``EDGE_DTYPE`` record each): OIP
# tensors have one datatype, so the integer fields and the float fields are a tensor each, named
# after their columns in order.
EDGE_INT_FIELDS = tuple(n for n in EDGE_DTYPE.names if EDGE_DTYPE[n].kind in "iu")
EDGE_FLOAT_FIELDS = tuple(n for n in EDGE_DTYPE.names if EDGE_DTYPE[n].kind == "f")


def _outputs(engine: Engine) -> list[TensorMetadata]:
    """What a frame's answer carries, per prediction (``-1``: the batch) or per kept edge."""
    scalars = ["collision_probability", "uncertainty"]
    if engine.has_shift_score:
        scalars.append("shift_score")
    return [
        *(TensorMetadata(name=name, datatype="FP32", shape=[-1]) for name in scalars),
        TensorMetadata(name="uncertain", datatype="BOOL", shape=[-1]),
        TensorMetadata(
            name="edges_" + "_".join(EDGE_INT_FIELDS),
            datatype="INT64",
            shape=[-1, len(EDGE_INT_FIELDS)],
        ),
        TensorMetadata(
            name="edges_" + "_".join(EDGE_FLOAT_FIELDS),
            datatype="FP32",
            shape=[-1, len(EDGE_FLOAT_FIELDS)],
        ),
    ]


def _metadata(engine: Engine) -> ModelMetadata:
    t, d = engine.window, engine.config.feature_dim
    return ModelMetadata(
        name=engine.name,
        versions=[engine.version],
        platform=PLATFORM,
        inputs=[
            # One frame's objects (anchors first) per step; a session holds up to T of them.
            TensorMetadata(name="object_features", datatype="FP32", shape=[-1, -1, d]),
            TensorMetadata(name="frame_mask", datatype="BOOL", shape=[-1, t]),
        ],
        outputs=_outputs(engine),
    )


@models_router.get(
    "/{model_name}",
    response_model=ModelMetadata,
    summary="OIP model metadata",
    responses=problems(*AUTH, 404, 503),
)
async def model_metadata(model_name: str, engine: EngineDep) -> ModelMetadata:
    _check_model(engine, model_name, None)
    return _metadata(engine)


@models_router.get(
    "/{model_name}/versions/{model_version}",
    response_model=ModelMetadata,
    summary="OIP model metadata of one version",
    responses=problems(*AUTH, 404, 503),
)
async def model_version_metadata(
    model_name: str, model_version: str, engine: EngineDep
) -> ModelMetadata:
    _check_model(engine, model_name, model_version)
    return _metadata(engine)


@models_router.get(
    "/{model_name}/ready",
    response_model=ModelReady,
    summary="OIP model readiness",
    responses=problems(*AUTH, 404, 503),
)
async def model_ready(model_name: str, engine: EngineDep) -> ModelReady:
    _check_model(engine, model_name, None)
    return ModelReady(name=engine.name, ready=True)


@models_router.get(
    "/{model_name}/versions/{model_version}/ready",
    response_model=ModelReady,
    summary="OIP readiness of one model version",
    responses=problems(*AUTH, 404, 503),
)
async def model_version_ready(model_name: str, model_version: str, engine: EngineDep) -> ModelReady:
    _check_model(engine, model_name, model_version)
    return ModelReady(name=engine.name, ready=True)
