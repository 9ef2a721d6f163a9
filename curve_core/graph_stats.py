"""The paper's graph metrics (Avg Deg, Avg Edges, Std Edges; Sec. 4), shared by lab and service."""

from __future__ import annotations

import numpy as np


def graph_stats(num_edges: np.ndarray, num_nodes: np.ndarray) -> dict[str, float]:
    """Avg Deg, Avg Edges and Std Edges over frames.

    Avg Deg is the mean over frames of ``2 E / N``: each directed edge counts at both its
    endpoints, the usual average degree (SPEC: CURVE's 5.78 is about 2K). Std Edges is the
    population standard deviation of the per-frame edge count.
    """
    edges, nodes = np.asarray(num_edges, dtype=float), np.asarray(num_nodes, dtype=float)
    if edges.size == 0:
        return {"avg_degree": 0.0, "avg_edges": 0.0, "std_edges": 0.0}
    return {
        "avg_degree": float(np.mean(2.0 * edges / np.maximum(nodes, 1.0))),
        "avg_edges": float(edges.mean()),
        "std_edges": float(edges.std()),
    }
