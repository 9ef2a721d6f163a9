"""Stored frames to API graphs, and the graph statistics both graph-returning routes share."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from curve_core.graph_stats import graph_stats as core_graph_stats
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
    """The paper's graph metrics over frames, as :func:`curve_core.graph_stats.graph_stats` defines
    them (the model card's tables use the same function)."""
    edges = np.array([len(f.edges) for f in frames], dtype=np.float64)
    nodes = np.array([len(f.nodes) for f in frames], dtype=np.float64)
    return GraphStats(**core_graph_stats(edges, nodes))


def window_info(frames: int, capacity: int) -> WindowInfo:
    return WindowInfo(capacity=capacity, frames=frames, complete=frames >= capacity)
