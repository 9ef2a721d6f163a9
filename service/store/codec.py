"""How a store that keeps bytes writes a frame record: a fixed header, then its three blocks.

A record is ``HEADER`` (format version, ``frame_index``, whether there is a timestamp, the
timestamp, image width and height, node, edge and embedding counts), then the ``NODE_DTYPE``
block, the ``EDGE_DTYPE`` block and the ``float32`` embedding as their raw bytes, little-endian.
Decoding is ``np.frombuffer`` over the record (no copy, no per-value Python object), and
``frame_from_bytes(frame_to_bytes(f))`` restores every value bit for bit (tested), but the
frame's shift distance: a store keeps it beside the embedding (``service/store/redis.py``).

Raw blocks rather than JSON: a record a third the size, and encoding and decoding that cost
no per-value Python work (BENCHMARKS.md, "The stored frame record"; ``make bench-scale``
reports the stored record's size and Redis's cost per frame).
"""

from __future__ import annotations

import math
import struct

import numpy as np

from curve_core.graph import EDGE_DTYPE, NODE_DTYPE
from service.records import GraphFrame

FORMAT_VERSION = 1
# version, frame_index, has timestamp, timestamp, width, height, nodes, edges, embedding dims
HEADER = struct.Struct("<BqBdiiiii")
_NODES = NODE_DTYPE.newbyteorder("<")
_EDGES = EDGE_DTYPE.newbyteorder("<")
_EMBEDDING = np.dtype("<f4")


class CodecError(ValueError):
    """Bytes that are not a frame record of this format."""


def frame_to_bytes(frame: GraphFrame) -> bytes:
    """One record: header, nodes, edges, embedding."""
    timestamp = frame.timestamp
    header = HEADER.pack(
        FORMAT_VERSION,
        frame.frame_index,
        timestamp is not None,
        math.nan if timestamp is None else timestamp,
        frame.width,
        frame.height,
        len(frame.nodes),
        len(frame.edges),
        len(frame.embedding),
    )
    return b"".join(
        (
            header,
            frame.nodes.astype(_NODES, copy=False).tobytes(),
            frame.edges.astype(_EDGES, copy=False).tobytes(),
            frame.embedding.astype(_EMBEDDING, copy=False).tobytes(),
        )
    )


def frame_from_bytes(raw: bytes) -> GraphFrame:
    """The record ``raw`` (read-only views of it); raises :class:`CodecError` if it is not one."""
    if len(raw) < HEADER.size:
        raise CodecError(f"a frame record has at least {HEADER.size} bytes, got {len(raw)}")
    version, index, has_time, timestamp, width, height, n, e, d = HEADER.unpack_from(raw)
    sizes = (n * _NODES.itemsize, e * _EDGES.itemsize, d * _EMBEDDING.itemsize)
    if version != FORMAT_VERSION or len(raw) != HEADER.size + sum(sizes):
        raise CodecError(f"not a version-{FORMAT_VERSION} frame record ({len(raw)} bytes)")
    offset = HEADER.size
    nodes = np.frombuffer(raw, _NODES, n, offset)
    edges = np.frombuffer(raw, _EDGES, e, offset + sizes[0])
    embedding = np.frombuffer(raw, _EMBEDDING, d, offset + sizes[0] + sizes[1])
    return GraphFrame(
        frame_index=index,
        timestamp=timestamp if has_time else None,
        width=width,
        height=height,
        nodes=nodes.astype(NODE_DTYPE, copy=False),
        edges=edges.astype(EDGE_DTYPE, copy=False),
        embedding=embedding.astype(np.float32, copy=False),
    )
