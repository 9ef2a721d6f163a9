"""Input preparation: the service's limits on a frame, in one validator, and its features.

The request schemas check shape (types, finiteness, ordered corners, known categories); this
checks what depends on settings (``CURVE_MAX_DETECTIONS``, ``CURVE_BBOX_TOLERANCE``), clips
boxes into the image and computes the model's features and the graph's node block once.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from curve_core.features import Anchor, Detection, FeatureError, Frame, frame_features
from curve_core.graph import node_block
from service.errors import InvalidInput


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
    """The settings-dependent checks of one frame, and what a frame becomes once it passes.

    Args:
        max_detections (int): detections per frame (anchors not counted).
        bbox_tolerance (float): how far, as a fraction of the image, a box may stick out.
        anchors (Sequence[Anchor]): the checkpoint's anchors, inserted before the detections.
    """

    max_detections: int
    bbox_tolerance: float
    anchors: Sequence[Anchor]

    def check_count(self, frame_index: int, detections: int) -> None:
        if detections > self.max_detections:
            raise InvalidInput(
                f"frame {frame_index} has {detections} detections; "
                f"at most {self.max_detections} are accepted"
            )

    def clip(self, frame: Frame) -> list[Detection]:
        """Boxes clipped into the image; a box further out than the tolerance is refused."""
        w, h, tol = frame.width, frame.height, self.bbox_tolerance
        clipped = []
        for k, det in enumerate(frame.detections):
            x_l, y_t, x_r, y_b = det.bbox
            if x_l < -tol * w or y_t < -tol * h or x_r > (1 + tol) * w or y_b > (1 + tol) * h:
                raise InvalidInput(
                    f"detections[{k}].bbox {list(det.bbox)} lies outside the {w}x{h} image "
                    f"by more than {tol:.0%} of its size"
                )
            box = (min(max(x_l, 0.0), w), min(max(y_t, 0.0), h),
                   min(max(x_r, 0.0), w), min(max(y_b, 0.0), h))  # fmt: skip
            clipped.append(Detection(det.category, box, det.track_id, det.score))
        return clipped

    def prepare(self, frame: Frame) -> PreparedFrame:
        """Check ``frame``, clip its boxes, compute its features and node block.

        Raises:
            InvalidInput: too many detections, a box outside the image beyond the tolerance,
                or a frame with no object at all (a checkpoint without anchors).
        """
        self.check_count(frame.frame_index, len(frame.detections))
        clipped = self.clip(frame)
        core = Frame(frame.width, frame.height, clipped, frame.frame_index, frame.timestamp)
        try:
            features = frame_features(core, self.anchors)
        except FeatureError as exc:  # the core's own guard; the schemas normally catch it first
            raise InvalidInput(str(exc)) from exc
        if len(features) == 0:
            raise InvalidInput("a frame needs at least one object (the checkpoint has no anchors)")
        nodes = node_block(self.anchors, clipped, frame.width, frame.height)
        return PreparedFrame(
            frame.frame_index, frame.timestamp, frame.width, frame.height, features, nodes
        )
