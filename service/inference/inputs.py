"""Input preparation: a parsed frame's boxes against the image, its features and nodes.

The request schemas check shape (types, finiteness, ordered corners, known categories) and the
detection cap (``CURVE_MAX_DETECTIONS``, before any detection is validated); this checks what
needs the image size (``CURVE_BBOX_TOLERANCE``), clips boxes into the image and computes the
model's features and the graph's node block once.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np

from curve_core.features import (
    Anchor,
    FeatureError,
    FrameBoxes,
    anchor_features,
    box_features,
)
from curve_core.graph import node_block
from service.errors import InvalidInput
from service.settings import Settings


@dataclass(frozen=True)
class PreparedFrame:
    """A validated frame: model features ``float32 (N, 15)`` and its ``NODE_DTYPE`` block ``(N,)``,
    anchors first."""

    frame_index: int
    timestamp: float | None
    width: int
    height: int
    features: np.ndarray
    nodes: np.ndarray


@dataclass(frozen=True)
class FrameLimits:
    """The box check of one frame, and what a frame becomes once it passes.

    Args:
        bbox_tolerance (float): how far, as a fraction of the image, a box may stick out.
        anchors (Sequence[Anchor]): the checkpoint's anchors, inserted before the detections.
    """

    bbox_tolerance: float
    anchors: Sequence[Anchor]

    @classmethod
    def from_settings(cls, settings: Settings, anchors: Sequence[Anchor]) -> FrameLimits:
        """``CURVE_BBOX_TOLERANCE`` with the served checkpoint's anchors."""
        return cls(settings.bbox_tolerance, anchors)

    @cached_property
    def anchor_rows(self) -> np.ndarray:
        """The anchors' feature rows ``float32 (A, 15)``, the same in every frame."""
        return anchor_features(self.anchors)

    def clip(self, frame: FrameBoxes) -> np.ndarray:
        """Boxes ``(M, 4)`` clipped into the image; a box further out than the tolerance is
        refused."""
        w, h, tol = frame.width, frame.height, self.bbox_tolerance
        size = np.array([w, h, w, h], dtype=np.float64)
        boxes = frame.boxes
        outside = (boxes[:, :2] < -tol * size[:2]).any(axis=1) | (
            boxes[:, 2:] > (1 + tol) * size[2:]
        ).any(axis=1)
        if outside.any():
            k = int(np.flatnonzero(outside)[0])
            raise InvalidInput(
                f"detections[{k}].bbox {boxes[k].tolist()} lies outside the {w}x{h} image "
                f"by more than {tol:.0%} of its size"
            )
        return np.clip(boxes, 0.0, size)

    def prepare(self, frame: FrameBoxes) -> PreparedFrame:
        """Check ``frame``, clip its boxes, compute its features and node block.

        Raises:
            InvalidInput: a box outside the image beyond the tolerance, a frame the core
                refuses, or a frame with no object at all (a checkpoint without anchors).
        """
        try:
            clipped = replace(frame, boxes=self.clip(frame))
            features = box_features(clipped, self.anchor_rows)
        except FeatureError as exc:  # the core's own guard; the schemas normally catch it first
            raise InvalidInput(str(exc)) from exc
        if len(features) == 0:
            raise InvalidInput("a frame needs at least one object (the checkpoint has no anchors)")
        return PreparedFrame(
            frame.frame_index,
            frame.timestamp,
            frame.width,
            frame.height,
            features,
            node_block(self.anchors, clipped),
        )
