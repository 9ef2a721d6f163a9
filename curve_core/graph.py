"""A frame's scene graph as two columnar blocks: the one record of nodes and edges.

The model's kept edges (:class:`~curve_core.model.outputs.FrameEncoding`) become an
``EDGE_DTYPE`` block once, right after the forward pass; a frame's objects become a
``NODE_DTYPE`` block once, when its features are computed. The service keeps these blocks in its
sessions and writes them to the wire as they are, so no per-edge Python object is built on the
way. The field names are the API's (``GraphEdge``, ``GraphNode``: a test keeps them equal).

Shapes and dtypes:
    - edges: ``(E,)`` of ``EDGE_DTYPE`` -- ``source``/``target`` node indices (anchors first),
      ``type`` the reported (argmax) relation type, ``score`` :math:`s_{ij}`, ``sigma``
      :math:`\\sigma_{ij}`, ``weight`` the edge's whole RGCN message weight (over its types);
    - nodes: ``(N,)`` of ``NODE_DTYPE`` -- ``category`` index into ``CATEGORIES``, ``bbox`` in
      pixels, ``anchor``, ``track_id`` (``NO_TRACK`` for none).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from curve_core.features import CATEGORIES, CATEGORY_INDEX, NO_TRACK, Anchor, FrameBoxes
from curve_core.model.outputs import FrameEncoding

EDGE_DTYPE = np.dtype(
    [
        ("source", np.int16),
        ("target", np.int16),
        ("type", np.int16),
        ("score", np.float32),
        ("sigma", np.float32),
        ("weight", np.float32),
    ]
)
NODE_DTYPE = np.dtype(
    [
        ("category", np.uint8),
        ("bbox", np.float64, (4,)),
        ("anchor", np.bool_),
        ("track_id", np.int64),
    ]
)


def edge_blocks(encoding: FrameEncoding) -> list[np.ndarray]:
    """The kept edges of every frame of ``encoding``, one ``EDGE_DTYPE`` block per frame.

    Edges are ordered by (source, target, type) within a frame. One ``nonzero`` over the batch.

    Shapes: ``encoding.relations (F, N, N, R)`` -> ``F`` blocks of ``(E_f,)``.
    """
    f, i, j, r = encoding.relations.nonzero(as_tuple=True)  # (E,) each, frame-major
    block = np.empty(len(f), dtype=EDGE_DTYPE)
    block["source"], block["target"], block["type"] = i.numpy(), j.numpy(), r.numpy()
    block["score"] = encoding.score[f, i, j].detach().float().numpy()
    block["sigma"] = encoding.sigma[f, i, j].detach().float().numpy()
    block["weight"] = encoding.weight[f, i, j].sum(-1).detach().float().numpy()  # over types
    counts = torch.bincount(f, minlength=encoding.relations.shape[0]).tolist()  # (F,)
    return np.split(block, np.cumsum(counts)[:-1])


def node_block(anchors: Sequence[Anchor], frame: FrameBoxes) -> np.ndarray:
    """A frame's nodes, anchors first (their normalised boxes scaled to this image's pixels)."""
    block = np.empty(len(anchors) + len(frame), dtype=NODE_DTYPE)
    k = len(anchors)
    block["category"][:k] = [CATEGORY_INDEX[a.category] for a in anchors]
    block["category"][k:] = frame.categories
    scale = np.array([frame.width, frame.height, frame.width, frame.height], dtype=np.float64)
    block["bbox"][:k] = np.array([a.box for a in anchors], dtype=np.float64).reshape(-1, 4) * scale
    block["bbox"][k:] = frame.boxes
    block["anchor"] = np.arange(len(block)) < k
    block["track_id"][:k] = NO_TRACK
    block["track_id"][k:] = frame.track_ids
    return block


def category_names(block: np.ndarray) -> list[str]:
    """The category names of a node block's rows."""
    return [CATEGORIES[c] for c in block["category"].tolist()]
