"""How a store that keeps bytes or JSON writes sessions: columns of the records' blocks.

``state_from_dict(state_to_dict(s))`` restores every value exactly (float32 and int columns
go through Python floats and ints, which hold them without loss).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from curve_core.graph import EDGE_DTYPE, NODE_DTYPE
from service.records import GraphFrame
from service.store.base import SessionState


def _columns(block: np.ndarray) -> dict[str, list[Any]]:
    return {name: block[name].tolist() for name in block.dtype.names}


def _block(columns: dict[str, list[Any]], dtype: np.dtype) -> np.ndarray:
    block = np.empty(len(columns[dtype.names[0]]), dtype=dtype)
    for name in dtype.names:
        block[name] = np.asarray(columns[name], dtype=dtype[name].base).reshape(block[name].shape)
    return block


def frame_to_dict(frame: GraphFrame) -> dict[str, Any]:
    return {
        "frame_index": frame.frame_index,
        "timestamp": frame.timestamp,
        "width": frame.width,
        "height": frame.height,
        "nodes": _columns(frame.nodes),
        "edges": _columns(frame.edges),
        "embedding": frame.embedding.tolist(),
    }


def frame_from_dict(data: dict[str, Any]) -> GraphFrame:
    return GraphFrame(
        frame_index=int(data["frame_index"]),
        timestamp=data["timestamp"],
        width=int(data["width"]),
        height=int(data["height"]),
        nodes=_block(data["nodes"], NODE_DTYPE),
        edges=_block(data["edges"], EDGE_DTYPE),
        embedding=np.asarray(data["embedding"], dtype=np.float32),
    )


def state_to_dict(state: SessionState) -> dict[str, Any]:
    return {
        "session_id": state.session_id,
        "frames": [frame_to_dict(f) for f in state.frames],
        "collision_probability": state.collision_probability,
        "uncertainty": state.uncertainty,
        "uncertain": state.uncertain,
        "created_at": state.created_at,
        "updated_at": state.updated_at,
    }


def state_from_dict(data: dict[str, Any]) -> SessionState:
    return SessionState(
        session_id=data["session_id"],
        frames=tuple(frame_from_dict(f) for f in data["frames"]),
        collision_probability=float(data["collision_probability"]),
        uncertainty=float(data["uncertainty"]),
        uncertain=bool(data["uncertain"]),
        created_at=float(data["created_at"]),
        updated_at=float(data["updated_at"]),
    )
