"""Footprints as oriented rectangles and their exact intersection test (separating axes).

Two convex polygons are disjoint if and only if some edge normal of one of them separates their
projections (the separating axis theorem); a rectangle has two distinct edge directions, so four
axes decide a pair. Touching rectangles count as intersecting.
"""

from __future__ import annotations

import numpy as np

# Corner signs (along-heading, left) in counter-clockwise order: front-left, rear-left, rear-right,
# front-right.
_CORNER_SIGNS = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])


def rect_corners(
    x: np.ndarray, y: np.ndarray, heading: np.ndarray, length: np.ndarray, width: np.ndarray
) -> np.ndarray:
    """Corners of oriented rectangles.

    Args:
        x, y (np.ndarray): centre, broadcastable to a common shape ``S``.
        heading (np.ndarray): direction of the length axis, radians from +x, counter-clockwise.
        length, width (np.ndarray): full extents along and across ``heading``.

    Returns:
        ``float64`` array ``S + (4, 2)``, corners counter-clockwise.
    """
    x, y, heading, length, width = np.broadcast_arrays(
        *(np.asarray(v, dtype=np.float64) for v in (x, y, heading, length, width))
    )
    c, s = np.cos(heading)[..., None], np.sin(heading)[..., None]  # S + (1,)
    along = 0.5 * length[..., None] * _CORNER_SIGNS[:, 0]  # S + (4,)
    left = 0.5 * width[..., None] * _CORNER_SIGNS[:, 1]  # S + (4,)
    cx = x[..., None] + c * along - s * left
    cy = y[..., None] + s * along + c * left
    return np.stack([cx, cy], axis=-1)  # S + (4, 2)


def rects_intersect(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Whether rectangles ``a`` and ``b`` overlap or touch (separating axis theorem).

    Args:
        a, b (np.ndarray): corners ``S + (4, 2)`` as returned by :func:`rect_corners`
            (any consistent corner order), broadcastable to each other.

    Returns:
        ``bool`` array ``S``.
    """
    a, b = np.broadcast_arrays(np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64))
    # Two edge directions per rectangle; their normals are the candidate axes (unnormalised:
    # only the order of projections matters).
    edges = np.stack([a[..., 1, :] - a[..., 0, :], a[..., 2, :] - a[..., 1, :]], axis=-2)
    edges = np.concatenate(
        [edges, np.stack([b[..., 1, :] - b[..., 0, :], b[..., 2, :] - b[..., 1, :]], axis=-2)],
        axis=-2,
    )  # S + (4, 2)
    normals = np.stack([-edges[..., 1], edges[..., 0]], axis=-1)  # S + (4 axes, 2)
    proj_a = np.einsum("...kc,...mc->...km", normals, a)  # S + (4 axes, 4 corners)
    proj_b = np.einsum("...kc,...mc->...km", normals, b)
    separated = (proj_a.max(-1) < proj_b.min(-1)) | (proj_b.max(-1) < proj_a.min(-1))  # S + (4,)
    return ~separated.any(-1)
