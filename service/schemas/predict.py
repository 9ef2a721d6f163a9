"""The stateless predict resource: 1..T frames in, one prediction out."""

from __future__ import annotations

from pydantic import ConfigDict, Field

from service.schemas.common import (
    EXAMPLE_FRAME,
    FrameGraph,
    FrameIn,
    GraphStats,
    ModelRef,
    Schema,
    WindowInfo,
)
from service.schemas.sessions import (
    EXAMPLE_GRAPH,
    EXAMPLE_MODEL,
    PROBABILITY,
    SHIFT_SCORE,
    UNCERTAIN,
    UNCERTAINTY,
)


class PredictRequest(Schema):
    model_config = ConfigDict(json_schema_extra={"examples": [{"frames": [EXAMPLE_FRAME]}]})

    frames: list[FrameIn] = Field(
        min_length=1, description="1..T frames, oldest first, strictly increasing frame_index"
    )


class PredictResponse(Schema):
    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {
                    "collision_probability": 0.04,
                    "uncertainty": 0.35,
                    "shift_score": 0.82,
                    "uncertain": False,
                    "window": {"capacity": 10, "frames": 1, "complete": False},
                    "frames": [EXAMPLE_GRAPH],
                    "stats": {"avg_degree": 0.4, "avg_edges": 1.0, "std_edges": 0.0},
                    "model": EXAMPLE_MODEL,
                }
            ]
        }
    )

    collision_probability: float = Field(ge=0, le=1, description=PROBABILITY)
    uncertainty: float = Field(ge=0, description=UNCERTAINTY)
    shift_score: float | None = Field(ge=0, description=SHIFT_SCORE)
    uncertain: bool = Field(description=UNCERTAIN)
    window: WindowInfo
    frames: list[FrameGraph]
    stats: GraphStats
    model: ModelRef
