"""Processed frames to API graphs, and the graph statistics both graph-returning routes share.

The wire form is read straight off the record's blocks (their field names are the schema's, a
test keeps them equal); pydantic validates the result once, with the response model.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from curve_core.features import Anchor
from curve_core.graph import EDGE_DTYPE, NO_TRACK, category_names
from curve_core.graph_stats import graph_stats
from service.records import GraphFrame
from service.schemas.common import FrameGraph, GraphStats, WindowInfo

EDGE_FIELDS = EDGE_DTYPE.names


def _nodes(frame: GraphFrame, anchors: Sequence[Anchor]) -> list[dict[str, Any]]:
    nodes = frame.nodes
    names = [a.name for a in anchors]
    return [
        {
            "id": i,
            "category": category,
            "bbox": bbox,
            "anchor": anchor,
            "track_id": None if track == NO_TRACK else track,
            "name": names[i] if anchor else None,
        }
        for i, (category, bbox, anchor, track) in enumerate(
            zip(
                category_names(nodes),
                nodes["bbox"].tolist(),
                nodes["anchor"].tolist(),
                nodes["track_id"].tolist(),
                strict=True,
            )
        )
    ]


def frame_graph(frame: GraphFrame, anchors: Sequence[Anchor]) -> FrameGraph:
    """One frame's sparse scene graph; node ``id`` is the index edges refer to."""
    return FrameGraph.model_validate(
        {
            "frame_index": frame.frame_index,
            "timestamp": frame.timestamp,
            "image": {"width": frame.width, "height": frame.height},
            "nodes": _nodes(frame, anchors),
            "edges": [dict(zip(EDGE_FIELDS, row, strict=True)) for row in frame.edges.tolist()],
        }
    )


def window_stats(frames: Sequence[GraphFrame]) -> GraphStats:
    """The paper's graph metrics over a window's frames: :func:`curve_core.graph_stats.graph_stats`
    (the model card's tables use the same function) on their edge and node counts."""
    edges = np.array([len(f.edges) for f in frames], dtype=np.float64)
    nodes = np.array([len(f.nodes) for f in frames], dtype=np.float64)
    return GraphStats(**graph_stats(edges, nodes))


def window_info(frames: int, capacity: int) -> WindowInfo:
    return WindowInfo(capacity=capacity, frames=frames, complete=frames >= capacity)
