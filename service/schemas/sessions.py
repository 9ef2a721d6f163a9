"""The sessions resource: a frame in, a prediction and graph out; session state and graphs."""

from __future__ import annotations

from pydantic import ConfigDict, Field

from service.schemas.common import FrameGraph, GraphStats, ModelRef, Schema, WindowInfo

EXAMPLE_GRAPH = {
    "frame_index": 0,
    "timestamp": 0.0,
    "image": {"width": 1280, "height": 720},
    "nodes": [
        {
            "id": 0,
            "category": "ego_car",
            "bbox": [540.0, 620.0, 740.0, 720.0],
            "anchor": True,
            "track_id": None,
            "name": "ego",
        },
        {
            "id": 4,
            "category": "car",
            "bbox": [600.0, 380.0, 760.0, 470.0],
            "anchor": False,
            "track_id": 7,
            "name": None,
        },
    ],
    "edges": [{"source": 4, "target": 0, "type": 3, "score": 0.93, "sigma": 0.41, "weight": 0.62}],
}
EXAMPLE_WINDOW = {"capacity": 10, "frames": 1, "complete": False}
EXAMPLE_MODEL = {"name": "curve", "version": "3.1.0"}
PROBABILITY = (
    "calibrated probability that the window leads to ego contact, at the source domain's "
    "base rate (the model card states it)"
)
UNCERTAINTY = "aleatoric: mean over classes of exp(logvar / 2) of the logit head"
SHIFT_SCORE = (
    "how far the window's frames lie from the training distribution (the mean over its frames "
    "of a squared Mahalanobis distance per dimension, on the checkpoint's shift features: for "
    "curve-v3 the node features' per-frame mean, spread and count; the checkpoint's reference "
    "gives its source quantiles, "
    "and above its 99th percentile the prediction is uncertain); null for a checkpoint without "
    "a shift density. The drift monitor watches it."
)
UNCERTAIN = (
    "the expected error rate min(p, 1 - p) exceeds the checkpoint's stated level, or the "
    "shift score exceeds the source reference's 99th percentile"
)


class FrameResponse(Schema):
    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {
                    "session_id": "car-42",
                    "frame_index": 0,
                    "window": EXAMPLE_WINDOW,
                    "collision_probability": 0.04,
                    "uncertainty": 0.35,
                    "shift_score": 0.82,
                    "uncertain": False,
                    "graph": EXAMPLE_GRAPH,
                    "model": EXAMPLE_MODEL,
                }
            ]
        }
    )

    session_id: str
    frame_index: int
    window: WindowInfo
    collision_probability: float = Field(ge=0, le=1, description=PROBABILITY)
    uncertainty: float = Field(ge=0, description=UNCERTAINTY)
    shift_score: float | None = Field(ge=0, description=SHIFT_SCORE)
    uncertain: bool = Field(description=UNCERTAIN)
    graph: FrameGraph | None = Field(
        description="this frame's graph; null with include_graph=false"
    )
    model: ModelRef


class SessionInfo(Schema):
    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {
                    "session_id": "car-42",
                    "window": {"capacity": 10, "frames": 10, "complete": True},
                    "last_frame_index": 57,
                    "collision_probability": 0.71,
                    "uncertainty": 0.44,
                    "uncertain": False,
                }
            ]
        }
    )

    session_id: str
    window: WindowInfo
    last_frame_index: int
    collision_probability: float
    uncertainty: float
    uncertain: bool


class SessionGraph(Schema):
    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {
                    "session_id": "car-42",
                    "window": EXAMPLE_WINDOW,
                    "frames": [EXAMPLE_GRAPH],
                    "stats": {"avg_degree": 0.4, "avg_edges": 1.0, "std_edges": 0.0},
                }
            ]
        }
    )

    session_id: str
    window: WindowInfo
    frames: list[FrameGraph] = Field(description="the window's graphs, oldest first")
    stats: GraphStats
