"""An independent polygon-overlap check (edge crossings and containment), not SAT.

Written differently from :mod:`curve_lab.sim.collision` on purpose: tests compare the two.
"""

from __future__ import annotations

from collections.abc import Sequence

Point = tuple[float, float]


def _segments_cross(p1: Point, p2: Point, q1: Point, q2: Point) -> bool:
    """Whether closed segments p1p2 and q1q2 share a point (orientation test)."""

    def orient(a: Point, b: Point, c: Point) -> float:
        return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])

    def on_segment(a: Point, b: Point, c: Point) -> bool:
        return min(a[0], b[0]) <= c[0] <= max(a[0], b[0]) and min(a[1], b[1]) <= c[1] <= max(
            a[1], b[1]
        )

    d1, d2 = orient(q1, q2, p1), orient(q1, q2, p2)
    d3, d4 = orient(p1, p2, q1), orient(p1, p2, q2)
    if ((d1 > 0 > d2) or (d1 < 0 < d2)) and ((d3 > 0 > d4) or (d3 < 0 < d4)):
        return True
    return any(
        d == 0 and on_segment(a, b, c)
        for d, a, b, c in ((d1, q1, q2, p1), (d2, q1, q2, p2), (d3, p1, p2, q1), (d4, p1, p2, q2))
    )


def _inside(poly: Sequence[Point], point: Point) -> bool:
    """Point in a convex counter-clockwise polygon (boundary included)."""
    for k in range(len(poly)):
        a, b = poly[k], poly[(k + 1) % len(poly)]
        if (b[0] - a[0]) * (point[1] - a[1]) - (b[1] - a[1]) * (point[0] - a[0]) < 0:
            return False
    return True


def reference_overlap(a: Sequence[Sequence[float]], b: Sequence[Sequence[float]]) -> bool:
    """Two convex polygons overlap iff an edge pair crosses or one holds a vertex of the other."""
    a, b = [tuple(p) for p in a], [tuple(p) for p in b]
    for i in range(4):
        for j in range(4):
            if _segments_cross(a[i], a[(i + 1) % 4], b[j], b[(j + 1) % 4]):
                return True
    return _inside(a, b[0]) or _inside(b, a[0])
