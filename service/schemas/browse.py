"""Browsing a tenant's sessions: the list, and the answers given for a window's frames."""

from __future__ import annotations

from pydantic import ConfigDict, Field

from service.schemas.common import Schema, WindowInfo
from service.schemas.sessions import PROBABILITY, UNCERTAIN, UNCERTAINTY


class SessionSummary(Schema):
    session_id: str
    idle_s: float = Field(ge=0, description="seconds since the session's last frame")


class SessionList(Schema):
    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {
                    "sessions": [
                        {"session_id": "car-42", "idle_s": 0.8},
                        {"session_id": "car-7", "idle_s": 41.2},
                    ],
                    "limit": 100,
                }
            ]
        }
    )

    sessions: list[SessionSummary] = Field(
        description="the caller's tenant's live sessions, most recently posted first"
    )
    limit: int = Field(description="at most this many are listed")


class FramePrediction(Schema):
    frame_index: int
    collision_probability: float = Field(ge=0, le=1, description=PROBABILITY)
    uncertainty: float = Field(ge=0, description=UNCERTAINTY)
    uncertain: bool = Field(description=UNCERTAIN)


class SessionPredictions(Schema):
    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {
                    "session_id": "car-42",
                    "window": {"capacity": 10, "frames": 2, "complete": False},
                    "predictions": [
                        {
                            "frame_index": 0,
                            "collision_probability": 0.012,
                            "uncertainty": 0.38,
                            "uncertain": False,
                        },
                        {
                            "frame_index": 1,
                            "collision_probability": 0.013,
                            "uncertainty": 0.40,
                            "uncertain": False,
                        },
                    ],
                }
            ]
        }
    )

    session_id: str
    window: WindowInfo
    predictions: list[FramePrediction] = Field(
        description="what each frame's POST answered, for the frames the window holds, oldest "
        "first (the graphs of GET /v1/sessions/{session_id}/graph are of the same frames)"
    )
