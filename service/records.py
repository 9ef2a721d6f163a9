"""The service's one record of a processed frame: its graph and its cached embedding.

Built once when the model has run (nodes from input preparation, edges from
:func:`curve_core.graph.edge_blocks`), kept as it is in a session, and written to the wire from
its blocks (:mod:`service.graphs`). Blocks are read-only, so a record can be shared.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from curve_core.graph import EDGE_DTYPE, NODE_DTYPE

# The record (slots) and its three arrays, each a read-only view of an owning array: CPython
# and numpy headers, not data (sys.getsizeof: 56 + 6 x 112 bytes on this build, rounded up).
FRAME_OVERHEAD_BYTES = 768


def _frozen(values: Any, dtype: Any) -> np.ndarray:
    """A read-only view (no copy when ``values`` already has the dtype)."""
    block = np.asarray(values, dtype=dtype).view()
    block.flags.writeable = False
    return block


@dataclass(frozen=True, slots=True)
class GraphFrame:
    """One frame the model processed.

    Attributes:
        nodes: ``NODE_DTYPE (N,)``, anchors first; ``bbox`` in pixels (clipped into the image).
        edges: ``EDGE_DTYPE (E,)``, the kept edges.
        embedding: ``float32 (D,)``, the frame's graph embedding :math:`g_t`.
        shift: the frame's distance from the training frames (``curve_core.model.density``),
            averaged over a window into its shift score; NaN for a model without a density.
    """

    frame_index: int
    timestamp: float | None
    width: int
    height: int
    nodes: np.ndarray
    edges: np.ndarray
    embedding: np.ndarray
    shift: float = math.nan
    nbytes: int = field(init=False, repr=False, compare=False)
    """Bytes of the frame's blocks plus an estimate of its Python objects' headers."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "nodes", _frozen(self.nodes, NODE_DTYPE))
        object.__setattr__(self, "edges", _frozen(self.edges, EDGE_DTYPE))
        object.__setattr__(self, "embedding", _frozen(self.embedding, np.float32).reshape(-1))
        blocks = self.nodes.nbytes + self.edges.nbytes + self.embedding.nbytes
        object.__setattr__(self, "nbytes", blocks + FRAME_OVERHEAD_BYTES)


class History(NamedTuple):
    """What a new frame's window takes from the frames before it: their cached embeddings
    ``float32 (H, D)`` and shift distances ``float32 (H,)``, oldest first."""

    embeddings: np.ndarray
    shifts: np.ndarray

    @classmethod
    def empty(cls) -> History:
        return cls(np.zeros((0, 0), np.float32), np.zeros(0, np.float32))

    def then(self, embeddings: np.ndarray, shifts: np.ndarray) -> History:
        """This history followed by new frames' ``embeddings (F, D)`` and ``shifts (F,)``."""
        if not len(self.embeddings):
            return History(embeddings, shifts)
        return History(
            np.concatenate([self.embeddings, embeddings]), np.concatenate([self.shifts, shifts])
        )

    @classmethod
    def of(cls, frames: Sequence[GraphFrame]) -> History:
        if not frames:
            return cls.empty()
        shifts = np.array([f.shift for f in frames], np.float32)
        return cls(np.stack([f.embedding for f in frames]), shifts)
