"""The kept edges of one encoded frame as plain Python values: the tests' independent reading
of a :class:`~curve_core.model.outputs.FrameEncoding`, which ``curve_core.graph.edge_blocks``
(what the service serves) is compared against."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from curve_core.model.outputs import FrameEncoding


@dataclass(frozen=True)
class Edge:
    """One kept, typed edge from ``source`` to ``target`` (node indices, anchors first)."""

    source: int
    target: int
    type: int
    score: float
    sigma: float
    weight: float


def frame_edges(encoding: FrameEncoding, frame: int) -> list[Edge]:
    """The kept edges of one frame, ordered by (source, target, type).

    ``Edge.type`` is the reported (argmax) type and ``Edge.weight`` the edge's whole message
    weight, summed over types (``weight[frame, i, j].sum(-1)``; with one-hot types that is the
    weight of its one type).
    """
    idx = encoding.relations[frame].nonzero().tolist()  # (E, 3)
    if not idx:
        return []
    src, dst, _ = (torch.tensor(col) for col in zip(*idx, strict=True))
    score = encoding.score[frame, src, dst].tolist()
    sigma = encoding.sigma[frame, src, dst].tolist()
    weight = encoding.weight[frame, src, dst].sum(-1).tolist()  # (E,)
    return [
        Edge(int(i), int(j), int(r), s, u, w)
        for (i, j, r), s, u, w in zip(idx, score, sigma, weight, strict=True)
    ]
