"""Pinhole camera on the ego: 3-D boxes to 2-D pixel boxes, near-plane clipping, occlusion.

Camera axes: ``x`` right, ``y`` down, ``z`` forward (optical axis). The camera sits
``forward_m`` ahead of the ego's centre at ``height_m`` above the road, pitched down by
``pitch_deg`` and rolled by ``roll_deg``. Its focal length in pixels follows from the horizontal
field of view, square pixels, principal point at the image centre:

.. math::
    f = \\frac{W / 2}{\\tan(\\mathrm{hfov} / 2)}, \\quad
    u = \\frac{W}{2} + f \\frac{x}{z}, \\quad v = \\frac{H}{2} + f \\frac{y}{z}

A box's 2-D extent is that of its eight corners, clipped against the near plane first (the
corners in front plus the points where the box's edges cross the plane), then to the image.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

NEAR_M = 0.3  # near plane, metres in front of the camera

# Box corners: footprint corners counter-clockwise (front-left, rear-left, rear-right,
# front-right) at the bottom, then the same at the top; the 12 edges between them.
_FOOTPRINT = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])
_EDGES = np.array(
    [[0, 1], [1, 2], [2, 3], [3, 0], [4, 5], [5, 6], [6, 7], [7, 4], [0, 4], [1, 5], [2, 6], [3, 7]]
)


@dataclass(frozen=True)
class Camera:
    """A pinhole camera mounted on the ego; angles in degrees, distances in metres."""

    width: int
    height: int
    hfov_deg: float = 90.0
    height_m: float = 1.6
    pitch_deg: float = 0.0  # positive looks down
    roll_deg: float = 0.0  # positive turns the image clockwise
    forward_m: float = 0.0

    @property
    def focal_px(self) -> float:
        return 0.5 * self.width / math.tan(math.radians(self.hfov_deg) / 2)

    def to_camera(
        self,
        points: np.ndarray,
        ego_x: np.ndarray,
        ego_y: np.ndarray,
        ego_heading: np.ndarray,
    ) -> np.ndarray:
        """World points to camera coordinates.

        Args:
            points (np.ndarray): ``S + (P, 3)`` world ``(x, y, z)``, ``z`` up from the road.
            ego_x, ego_y, ego_heading (np.ndarray): ego pose, broadcastable to ``S``.

        Returns:
            ``float64`` array ``S + (P, 3)``: ``(x right, y down, z forward)``.
        """
        c, s = np.cos(ego_heading)[..., None], np.sin(ego_heading)[..., None]
        cam_x = ego_x[..., None] + self.forward_m * c
        cam_y = ego_y[..., None] + self.forward_m * s
        dx, dy = points[..., 0] - cam_x, points[..., 1] - cam_y
        forward = dx * c + dy * s
        right = dx * s - dy * c
        down = self.height_m - points[..., 2]
        pitch, roll = math.radians(self.pitch_deg), math.radians(self.roll_deg)
        z = forward * math.cos(pitch) + down * math.sin(pitch)
        y = -forward * math.sin(pitch) + down * math.cos(pitch)
        x_r = right * math.cos(roll) - y * math.sin(roll)
        y_r = right * math.sin(roll) + y * math.cos(roll)
        return np.stack([x_r, y_r, z], axis=-1)

    def project(self, points_cam: np.ndarray) -> np.ndarray:
        """Camera points ``(..., 3)`` with ``z > 0`` to pixels ``(..., 2)`` ``(u, v)``."""
        f = self.focal_px
        z = points_cam[..., 2]
        u = 0.5 * self.width + f * points_cam[..., 0] / z
        v = 0.5 * self.height + f * points_cam[..., 1] / z
        return np.stack([u, v], axis=-1)

    def boxes(self, corners_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """2-D boxes of 3-D boxes given by their corners in camera coordinates.

        Args:
            corners_cam (np.ndarray): ``S + (8, 3)``, corner order of :func:`box_corners`.

        Returns:
            ``(boxes, visible, depth)``: ``float64`` ``S + (4,)`` boxes ``(xL, yT, xR, yB)``
            clipped to the image; ``bool`` ``S`` (some part in front of the near plane and inside
            the image); ``float64`` ``S`` depth of the nearest visible point (``inf`` if none).
        """
        z = corners_cam[..., 2]  # S + (8,)
        front = z >= NEAR_M
        a, b = corners_cam[..., _EDGES[:, 0], :], corners_cam[..., _EDGES[:, 1], :]  # S+(12, 3)
        za, zb = a[..., 2], b[..., 2]
        crosses = (za >= NEAR_M) != (zb >= NEAR_M)
        t = np.where(crosses, (NEAR_M - za) / np.where(crosses, zb - za, 1.0), 0.0)
        cut = a + t[..., None] * (b - a)  # S + (12, 3), on the near plane where it crosses
        pts = np.concatenate([corners_cam, cut], axis=-2)  # S + (20, 3)
        ok = np.concatenate([front, crosses], axis=-1)  # S + (20,)
        safe = np.where(ok[..., None], pts, np.array([0.0, 0.0, 1.0]))
        uv = self.project(safe)  # S + (20, 2)
        lo = np.where(ok[..., None], uv, np.inf).min(axis=-2)  # S + (2,)
        hi = np.where(ok[..., None], uv, -np.inf).max(axis=-2)
        size = np.array([self.width, self.height], dtype=np.float64)
        lo, hi = np.clip(lo, 0.0, size), np.clip(hi, 0.0, size)
        visible = front.any(axis=-1) & (hi[..., 0] > lo[..., 0]) & (hi[..., 1] > lo[..., 1])
        depth = np.where(front, z, np.inf).min(axis=-1)
        depth = np.where(front.any(axis=-1), depth, np.inf)
        return np.concatenate([lo, hi], axis=-1), visible, depth


def box_corners(
    x: np.ndarray,
    y: np.ndarray,
    heading: np.ndarray,
    length: np.ndarray,
    width: np.ndarray,
    height: np.ndarray,
    z0: np.ndarray | float = 0.0,
) -> np.ndarray:
    """World corners of oriented 3-D boxes standing on (or ``z0`` above) the road.

    All arguments broadcast to a common shape ``S``; returns ``float64`` ``S + (8, 3)``.
    """
    x, y, heading, length, width, height, z0 = np.broadcast_arrays(
        *(np.asarray(v, dtype=np.float64) for v in (x, y, heading, length, width, height, z0))
    )
    c, s = np.cos(heading)[..., None], np.sin(heading)[..., None]
    along = 0.5 * length[..., None] * _FOOTPRINT[:, 0]  # S + (4,)
    left = 0.5 * width[..., None] * _FOOTPRINT[:, 1]
    fx = x[..., None] + c * along - s * left
    fy = y[..., None] + s * along + c * left
    bottom = np.broadcast_to(z0[..., None], fx.shape)
    top = bottom + height[..., None]
    xs = np.concatenate([fx, fx], axis=-1)
    ys = np.concatenate([fy, fy], axis=-1)
    zs = np.concatenate([bottom, top], axis=-1)
    return np.stack([xs, ys, zs], axis=-1)


def occluded_fraction(
    boxes: np.ndarray, visible: np.ndarray, depth: np.ndarray, occluder: np.ndarray, grid: int = 4
) -> np.ndarray:
    """Fraction of each box hidden behind nearer occluding boxes, by sampling a grid of points.

    Args:
        boxes (np.ndarray): ``(L, N, 4)`` image boxes.
        visible (np.ndarray): ``(L, N)`` bool; invisible boxes neither occlude nor are measured.
        depth (np.ndarray): ``(L, N)`` depth of each box's nearest point.
        occluder (np.ndarray): ``(N,)`` bool, objects that hide what is behind them (vehicles
            and people; thin signs and lights do not).
        grid (int, optional): samples per side of each box (default: 4).

    Returns:
        ``float64`` ``(L, N)`` in ``[0, 1]`` (0 for invisible boxes).
    """
    frac = (np.arange(grid) + 0.5) / grid
    gx, gy = np.meshgrid(frac, frac, indexing="xy")
    gx, gy = gx.ravel(), gy.ravel()  # (G,)
    px = boxes[..., 0, None] + gx * (boxes[..., 2, None] - boxes[..., 0, None])  # (L, N, G)
    py = boxes[..., 1, None] + gy * (boxes[..., 3, None] - boxes[..., 1, None])
    occ = np.flatnonzero(occluder)
    ob = boxes[:, occ]  # (L, M, 4)
    inside = (
        (px[..., None] >= ob[:, None, None, :, 0])
        & (px[..., None] <= ob[:, None, None, :, 2])
        & (py[..., None] >= ob[:, None, None, :, 1])
        & (py[..., None] <= ob[:, None, None, :, 3])
    )  # (L, N, G, M)
    nearer = (depth[:, None, occ] < depth[:, :, None]) & visible[:, None, occ]  # (L, N, M)
    hidden = (inside & nearer[:, :, None, :]).any(axis=-1).mean(axis=-1)  # (L, N)
    return np.where(visible, hidden, 0.0)
