"""A forward-looking pinhole camera on the ego: road-aligned 3-D boxes to normalised 2-D boxes.

Road coordinates are metres relative to the camera: ``lateral`` to the right of the ego lane's
centre line, ``distance`` forward along the road, heights above the road. The focal length
follows from the horizontal field of view, so a normalised box depends on the image's aspect
ratio only, never on its resolution:

    u / W = 1/2 + f_w x / z,    v / H = 1/2 + f_w (W / H) y / z,    f_w = 1 / (2 tan(hfov / 2))
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Camera:
    """A pinhole camera ``height_m`` above the road, pitched down by ``pitch_deg``."""

    aspect: float = 16 / 9  # image width / height
    hfov_deg: float = 90.0
    height_m: float = 1.6
    pitch_deg: float = 2.0
    near_m: float = 1.0  # objects whose near face is closer than this are not in view
    max_range_m: float = 120.0

    @property
    def focal_w(self) -> float:
        """Focal length in units of the image width."""
        return 0.5 / math.tan(math.radians(self.hfov_deg) / 2)

    def project(
        self, lateral: np.ndarray, distance: np.ndarray, dims: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Boxes ``(T, K)`` in view -> normalised 2-D boxes ``(T, K, 4)`` and ``visible (T, K)``.

        ``lateral`` is each box's centre, ``distance`` its near face, both ``(T, K)``; ``dims``
        is ``(K, 3)``: length, width, height in metres. Boxes are clipped to the image.
        """
        length, width, height = (dims[:, i][None, :, None] for i in range(3))  # (1, K, 1)
        corner = np.array([[a, b, c] for a in (0, 1) for b in (-0.5, 0.5) for c in (0, 1)])
        forward = distance[..., None] + corner[:, 0] * length  # (T, K, 8)
        right = lateral[..., None] + corner[:, 1] * width
        down = self.height_m - corner[:, 2] * height
        pitch = math.radians(self.pitch_deg)
        z = forward * math.cos(pitch) + down * math.sin(pitch)
        y = -forward * math.sin(pitch) + down * math.cos(pitch)
        z_safe = np.maximum(z, 1e-6)
        u = 0.5 + self.focal_w * right / z_safe
        v = 0.5 + self.focal_w * self.aspect * y / z_safe
        boxes = np.stack([u.min(-1), v.min(-1), u.max(-1), v.max(-1)], axis=-1)
        boxes = np.clip(boxes, 0.0, 1.0)
        in_range = (distance >= self.near_m) & (distance <= self.max_range_m) & (z > 0).all(-1)
        non_empty = (boxes[..., 2] > boxes[..., 0]) & (boxes[..., 3] > boxes[..., 1])
        return boxes, in_range & non_empty


def occluded(
    boxes: np.ndarray, distance: np.ndarray, visible: np.ndarray, limit: float
) -> np.ndarray:
    """``(T, K)``: visible boxes ``(T, K, 4)`` more than ``limit`` covered by one nearer box."""
    lo = np.maximum(boxes[:, :, None, :2], boxes[:, None, :, :2])  # (T, K, K, 2): i under j
    hi = np.minimum(boxes[:, :, None, 2:], boxes[:, None, :, 2:])
    overlap = np.clip(hi - lo, 0.0, None).prod(-1)
    area = np.maximum((boxes[..., 2:] - boxes[..., :2]).prod(-1), 1e-12)  # (T, K)
    nearer = (distance[:, None, :] < distance[:, :, None]) & visible[:, None, :]
    cover = np.where(nearer, overlap / area[:, :, None], 0.0).max(-1, initial=0.0)
    return visible & (cover > limit)
