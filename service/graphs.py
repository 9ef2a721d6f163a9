"""Stored frames to API graphs, and the graph statistics both graph-returning routes share."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from service.schemas.common import (
    FrameGraph,
    GraphEdge,
    GraphNode,
    GraphStats,
    ImageSize,
    WindowInfo,
)
from service.store.base import FrameRecord


def frame_graph(frame: FrameRecord) -> FrameGraph:
    """One frame's sparse scene graph; node ``id`` is the index edges refer to."""
    return FrameGraph(
        frame_index=frame.frame_index,
        timestamp=frame.timestamp,
        image=ImageSize(width=frame.width, height=frame.height),
        nodes=[
            GraphNode(
                id=i,
                category=n.category,
                bbox=n.bbox,
                anchor=n.anchor,
                track_id=n.track_id,
                name=n.name,
            )
            for i, n in enumerate(frame.nodes)
        ],
        edges=[GraphEdge(**e._asdict()) for e in frame.edges],
    )


def graph_stats(frames: Sequence[FrameRecord]) -> GraphStats:
    """The paper's graph metrics over frames.

    ``avg_edges`` is the mean number of kept (directed, typed) edges per frame, ``std_edges``
    its population standard deviation, and ``avg_degree`` the mean over frames of
    :math:`2E/N` -- each directed edge counted at both endpoints, :math:`N` the frame's nodes
    (anchors included).
    """
    if not frames:
        return GraphStats(avg_degree=0.0, avg_edges=0.0, std_edges=0.0)
    edges = np.array([len(f.edges) for f in frames], dtype=np.float64)
    nodes = np.array([len(f.nodes) for f in frames], dtype=np.float64)
    degree = np.divide(2.0 * edges, nodes, out=np.zeros_like(edges), where=nodes > 0)
    return GraphStats(
        avg_degree=float(degree.mean()), avg_edges=float(edges.mean()), std_edges=float(edges.std())
    )


def window_info(frames: int, capacity: int) -> WindowInfo:
    return WindowInfo(capacity=capacity, frames=frames, complete=frames >= capacity)
