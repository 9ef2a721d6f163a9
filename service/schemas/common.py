"""Models shared by several resources: the frame a client posts and the graph it gets back."""

from __future__ import annotations

from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, field_validator, model_validator

from curve_core.features import CATEGORIES, CATEGORY_INDEX, FrameBoxes, track_ids

# The detector's category vocabulary (SPEC §2, one-hot order); anything else is a 422.
Category = Literal[CATEGORIES]  # type: ignore[valid-type]
# Strict: a JSON number only (an integer is a fine float), never `true` or "1".
Finite = Annotated[float, Field(allow_inf_nan=False, strict=True)]
Int64 = Annotated[int, Field(ge=-(2**63), le=2**63 - 1, strict=True)]
MAX_IMAGE_SIDE = 65_535

EXAMPLE_FRAME = {
    "frame_index": 0,
    "timestamp": 0.0,
    "image": {"width": 1280, "height": 720},
    "detections": [
        {"category": "car", "bbox": [600.0, 380.0, 760.0, 470.0], "track_id": 7, "score": 0.91},
        {"category": "ped", "bbox": [1010.0, 350.0, 1050.0, 460.0], "track_id": 12, "score": 0.8},
    ],
}


class DetectionCapExceeded(Exception):
    """A frame with more detections than the validation context's ``max_detections``.

    Not a ``ValueError``, so pydantic lets it through instead of folding it into a validation
    error: the route answers it with the service's own 422.
    """

    def __init__(self, frame_index: int | None, detections: int, cap: int) -> None:
        super().__init__(frame_index, detections, cap)
        self.frame_index, self.detections, self.cap = frame_index, detections, cap


class Schema(BaseModel):
    """Base of every model: NaN and infinities are refused, unknown fields ignored."""

    model_config = ConfigDict(allow_inf_nan=False, extra="ignore")


class ImageSize(Schema):
    width: int = Field(gt=0, le=MAX_IMAGE_SIDE, strict=True, description="image width in pixels")
    height: int = Field(gt=0, le=MAX_IMAGE_SIDE, strict=True, description="image height in pixels")


class DetectionIn(Schema):
    """One detected object; ``bbox`` is ``[xL, yT, xR, yB]`` in pixels of the frame's image."""

    category: Category = Field(description=f"one of {', '.join(CATEGORIES)}")
    bbox: tuple[Finite, Finite, Finite, Finite] = Field(
        description="[xL, yT, xR, yB] in pixels; xR >= xL, yB >= yT; a box may stick out of "
        "the image by CURVE_BBOX_TOLERANCE of its size and is then clipped"
    )
    track_id: Int64 | None = Field(None, description="the detector's track id, echoed back")
    score: Finite | None = Field(None, description="detector confidence (not used by the model)")

    @model_validator(mode="after")
    def _ordered_corners(self) -> DetectionIn:
        x_l, y_t, x_r, y_b = self.bbox
        if x_r < x_l or y_b < y_t:
            raise ValueError(f"bbox must have xR >= xL and yB >= yT, got {list(self.bbox)}")
        return self


class FrameIn(Schema):
    """One frame of detections (the anchors are inserted by the service, never sent)."""

    model_config = ConfigDict(json_schema_extra={"examples": [EXAMPLE_FRAME]})

    frame_index: int = Field(
        ge=0, le=2**63 - 1, strict=True, description="strictly increasing per session"
    )
    timestamp: Finite | None = Field(None, description="seconds, echoed back")
    image: ImageSize
    detections: list[DetectionIn] = Field(
        default_factory=list, description="at most CURVE_MAX_DETECTIONS"
    )

    @field_validator("detections", mode="before")
    @classmethod
    def _cap_before_validation(cls, value: Any, info: ValidationInfo) -> Any:
        """With a ``max_detections`` context, a frame over the cap is refused before any of its
        detections is validated (a 12,000-detection body costs its JSON parse, no more)."""
        cap = (info.context or {}).get("max_detections")
        if cap is not None and isinstance(value, list) and len(value) > cap:
            raise DetectionCapExceeded(info.data.get("frame_index"), len(value), cap)
        return value

    def to_boxes(self) -> FrameBoxes:
        """The frame as the core's columns, one array each (boxes in pixels, not yet clipped):
        what both POST routes hand on."""
        detections = self.detections
        return FrameBoxes(
            width=self.image.width,
            height=self.image.height,
            boxes=np.array([d.bbox for d in detections], dtype=np.float64).reshape(-1, 4),
            categories=np.array([CATEGORY_INDEX[d.category] for d in detections], np.int64),
            track_ids=track_ids([d.track_id for d in detections]),
            frame_index=self.frame_index,
            timestamp=self.timestamp,
        )


class WindowInfo(Schema):
    capacity: int = Field(description="T, the checkpoint's window")
    frames: int = Field(description="frames held now")
    complete: bool = Field(description="frames == capacity")


class ModelRef(Schema):
    name: str
    version: str


class GraphNode(Schema):
    id: int = Field(description="node index; edges refer to it (anchors first)")
    category: str
    bbox: tuple[float, float, float, float] = Field(
        description="[xL, yT, xR, yB] in pixels of the frame's image, as the model saw it"
    )
    anchor: bool = Field(description="inserted by the service (ego car, lane references)")
    track_id: int | None = None
    name: str | None = Field(None, description="the anchor's name (null for detections)")


class GraphEdge(Schema):
    source: int
    target: int
    type: int = Field(description="relation type, argmax channel of the rectified mean")
    score: float = Field(description="relation confidence s_ij")
    sigma: float = Field(description="relation uncertainty sigma_ij")
    weight: float = Field(description="message weight of the edge in the RGCN")


class FrameGraph(Schema):
    """The sparse scene graph the model reasoned over for one frame."""

    frame_index: int
    timestamp: float | None = None
    image: ImageSize
    nodes: list[GraphNode]
    edges: list[GraphEdge]


class GraphStats(Schema):
    """Graph metrics over frames (paper's Avg Deg, Avg Edges, Std Edges)."""

    avg_degree: float = Field(description="mean over frames of 2 E / N")
    avg_edges: float = Field(description="mean kept edges per frame")
    std_edges: float = Field(description="population standard deviation of edges per frame")
