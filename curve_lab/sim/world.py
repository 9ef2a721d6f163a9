"""Road layouts in road coordinates and the static roadside objects (lights, signs).

Road coordinates ``(s, d)``: ``s`` is arc length along the reference line (the right kerb of the
carriageway), ``d`` the lateral offset to the left of it. A road has constant curvature
``kappa`` (0 = straight, ``|kappa| <= 1/250`` = gently curved), so the reference line is a circular
arc and the world pose of ``(s, d)`` has a closed form (:func:`road_to_world`). Speeds along ``s``
are not rescaled by ``1 - kappa d`` (under 4% at the curvatures and offsets used).

Lanes are ``lane_width`` wide: forward lanes (the ego's direction) have centres
``lane_width * (i + 0.5)``, opposite lanes follow on their left. Junction layouts are straight
and carry a perpendicular cross road at ``s = junction_s``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from curve_core.features import CATEGORY_INDEX

LANE_WIDTH_M = 3.5
PARKING_STRIP_M = 2.2  # right-kerb parking strip on urban roads
SIDEWALK_M = 3.0
LIGHT = CATEGORY_INDEX["light"]
SIGN = CATEGORY_INDEX["sign"]


@dataclass(frozen=True)
class Road:
    """One episode's road. ``lanes_opp = 0`` is a one-way carriageway (a highway's half)."""

    layout: str
    curvature: float  # 1/m, positive turns left
    lanes_fwd: int
    lanes_opp: int
    lane_width: float = LANE_WIDTH_M
    parking: bool = False  # a parking strip right of the right kerb
    junction_s: float = math.nan  # s of the cross road's centre line (junction layout only)
    cross_half_width: float = 7.0  # half width of the cross road

    @property
    def left_edge(self) -> float:
        return self.lane_width * (self.lanes_fwd + self.lanes_opp)

    def fwd_lane(self, i: int) -> float:
        """Centre ``d`` of forward lane ``i`` (0 = rightmost)."""
        return self.lane_width * (i + 0.5)

    def opp_lane(self, j: int) -> float:
        """Centre ``d`` of opposite lane ``j`` (0 = nearest the centre line)."""
        return self.lane_width * (self.lanes_fwd + j + 0.5)

    @property
    def right_kerb(self) -> float:
        return -PARKING_STRIP_M if self.parking else 0.0

    @property
    def right_sidewalk(self) -> float:
        """Centre ``d`` of the right sidewalk (or the hard shoulder's outer edge)."""
        return self.right_kerb - 0.5 * SIDEWALK_M

    @property
    def left_sidewalk(self) -> float:
        return self.left_edge + 0.5 * SIDEWALK_M


def road_to_world(
    curvature: np.ndarray | float, s: np.ndarray, d: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World pose of road coordinates on a constant-curvature road starting at the origin along +x.

    .. math::
        \\theta = \\kappa s, \\quad
        p = \\Big(\\frac{\\sin\\theta}{\\kappa}, \\frac{1 - \\cos\\theta}{\\kappa}\\Big)
            + d\\,(-\\sin\\theta, \\cos\\theta)

    written with ``sinc`` so that ``kappa = 0`` (a straight road) needs no special case.

    Args:
        curvature (np.ndarray | float): ``kappa`` in 1/m, broadcastable to ``s``.
        s, d (np.ndarray): road coordinates, same shape ``S``.

    Returns:
        ``(x, y, theta)`` ``float64`` arrays ``S``: position and the road's heading there.
    """
    s = np.asarray(s, dtype=np.float64)
    theta = np.asarray(curvature, dtype=np.float64) * s
    half = 0.5 * theta
    x = s * np.sinc(theta / np.pi)  # sin(theta) / kappa
    y = s * np.sin(half) * np.sinc(half / np.pi)  # (1 - cos(theta)) / kappa
    sin_t, cos_t = np.sin(theta), np.cos(theta)
    return x - d * sin_t, y + d * cos_t, np.broadcast_to(theta, x.shape).copy()


@dataclass
class StaticObjects:
    """Roadside objects of one episode, each field ``float64``/``int64`` of shape ``(M,)``.

    ``z0`` is the height of the box's bottom (signs and lights sit on poles; the pole is not part
    of a detector's box). ``category`` holds indices into ``curve_core.features.CATEGORIES``.
    """

    s: np.ndarray
    d: np.ndarray
    z0: np.ndarray
    length: np.ndarray  # extent along the road
    width: np.ndarray  # extent across the road
    height: np.ndarray
    category: np.ndarray

    def __len__(self) -> int:
        return int(self.s.shape[0])


def _objects(rows: list[tuple[float, float, float, float, float, float, int]]) -> StaticObjects:
    arr = np.array(rows, dtype=np.float64).reshape(-1, 7)
    return StaticObjects(*(arr[:, i] for i in range(6)), arr[:, 6].astype(np.int64))


def _sign(s: float, d: float, rng: np.random.Generator) -> tuple:
    size = rng.uniform(0.6, 1.0)
    return (s, d, rng.uniform(1.8, 2.6), 0.1, size, size, SIGN)


def _light(s: float, d: float, z0: float) -> tuple:
    return (s, d, z0, 0.35, 0.35, 1.0, LIGHT)


def roadside_objects(
    road: Road,
    s_range: tuple[float, float],
    spacing: tuple[float, float],
    light_share: float,
    rng: np.random.Generator,
) -> StaticObjects:
    """Signs and traffic lights along both road sides, gantries on highways, junction signals.

    Args:
        road (Road): the episode's road.
        s_range (tuple[float, float]): the stretch of road to furnish.
        spacing (tuple[float, float]): range of the gap between consecutive roadside objects.
        light_share (float): probability that a roadside object is a light rather than a sign.
        rng (np.random.Generator): the episode's physics stream.
    """
    rows: list[tuple] = []
    s_lo, s_hi = s_range
    for d_side in (road.right_kerb - 1.0, road.left_edge + 1.0):
        s = s_lo + rng.uniform(0.0, spacing[1])
        while s < s_hi:
            if rng.random() < light_share:
                rows.append(_light(s, d_side, rng.uniform(2.4, 3.4)))
            else:
                rows.append(_sign(s, d_side, rng))
            s += rng.uniform(*spacing)
    if road.layout == "highway":
        s = s_lo + rng.uniform(30.0, 200.0)
        while s < s_hi:  # overhead direction-sign gantries across the carriageway
            for i in range(road.lanes_fwd):
                rows.append((s, road.fwd_lane(i), 5.5, 0.2, road.lane_width * 0.9, 2.0, SIGN))
            s += rng.uniform(250.0, 450.0)
    if road.layout == "junction":
        rows += _junction_signals(road, rng)
    return _objects(rows)


def _junction_signals(road: Road, rng: np.random.Generator) -> list[tuple]:
    """Signal heads at each corner, overhead heads over each approach lane, corner signs."""
    rows: list[tuple] = []
    half = road.cross_half_width
    corners_d = (road.right_kerb - 0.8, road.left_edge + 0.8)
    for s_line in (road.junction_s - half - 2.0, road.junction_s + half + 2.0):
        for d in corners_d:
            rows.append(_light(s_line, d, 2.6))
            rows.append(_sign(s_line + rng.uniform(-1.0, 1.0), d + math.copysign(0.6, d), rng))
        for i in range(road.lanes_fwd):
            rows.append(_light(s_line, road.fwd_lane(i), 5.2))
    return rows
