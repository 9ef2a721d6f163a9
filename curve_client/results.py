"""The service's response documents as frozen dataclasses: what the client returns.

Each class mirrors the OpenAPI schema of the same name in ``openapi.yaml`` (a test compares them
field by field, so they cannot drift apart). A field the client does not know yet, which a newer
server may send, is kept in ``extra`` instead of being refused: upgrading the server never breaks
a client. The client imports no server code, so these are its own classes.
"""

from __future__ import annotations

import dataclasses
import functools
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Self, TypeVar

T = TypeVar("T")


class ResponseError(ValueError):
    """A response body the client cannot read as the document it expected."""


@dataclass(frozen=True, kw_only=True)
class Document:
    """Base of every result: ``extra`` holds the fields of the JSON this class does not know."""

    extra: Mapping[str, Any] = field(default_factory=dict, repr=False, compare=False)

    @classmethod
    def from_json(cls, data: Any) -> Self:
        return decode(cls, data)


@dataclass(frozen=True, kw_only=True)
class ImageSize(Document):
    width: int
    height: int


@dataclass(frozen=True, kw_only=True)
class WindowInfo(Document):
    capacity: int  # T, the checkpoint's window
    frames: int  # frames held now
    complete: bool


@dataclass(frozen=True, kw_only=True)
class ModelRef(Document):
    name: str
    version: str


@dataclass(frozen=True, kw_only=True)
class GraphNode(Document):
    id: int  # edges refer to it; anchors first
    category: str
    bbox: tuple[float, float, float, float]  # [xL, yT, xR, yB] in pixels, as the model saw it
    anchor: bool  # inserted by the service (ego car, lane references)
    track_id: int | None = None
    name: str | None = None  # an anchor's name


@dataclass(frozen=True, kw_only=True)
class GraphEdge(Document):
    source: int
    target: int
    type: int  # relation type
    score: float  # relation confidence
    sigma: float  # relation uncertainty
    weight: float  # message weight in the RGCN


@dataclass(frozen=True, kw_only=True)
class FrameGraph(Document):
    frame_index: int
    timestamp: float | None = None
    image: ImageSize
    nodes: tuple[GraphNode, ...]
    edges: tuple[GraphEdge, ...]


@dataclass(frozen=True, kw_only=True)
class GraphStats(Document):
    avg_degree: float
    avg_edges: float
    std_edges: float


@dataclass(frozen=True, kw_only=True)
class FrameResponse(Document):
    """The answer to one posted frame: the window's prediction and this frame's graph."""

    session_id: str
    frame_index: int
    window: WindowInfo
    collision_probability: float
    uncertainty: float
    # None for a checkpoint without a shift density (and from servers before the field)
    shift_score: float | None = None
    uncertain: bool
    graph: FrameGraph | None  # None when asked with include_graph=False
    model: ModelRef


@dataclass(frozen=True, kw_only=True)
class PredictResponse(Document):
    """The stateless prediction over 1..T frames."""

    collision_probability: float
    uncertainty: float
    shift_score: float | None = None
    uncertain: bool
    window: WindowInfo
    frames: tuple[FrameGraph, ...]
    stats: GraphStats
    model: ModelRef


@dataclass(frozen=True, kw_only=True)
class SessionInfo(Document):
    session_id: str
    window: WindowInfo
    last_frame_index: int
    collision_probability: float
    uncertainty: float
    uncertain: bool


@dataclass(frozen=True, kw_only=True)
class SessionGraph(Document):
    session_id: str
    window: WindowInfo
    frames: tuple[FrameGraph, ...]  # oldest first
    stats: GraphStats


@dataclass(frozen=True, kw_only=True)
class SessionSummary(Document):
    session_id: str
    idle_s: float  # seconds since the session's last frame


@dataclass(frozen=True, kw_only=True)
class SessionList(Document):
    """The caller's tenant's live sessions, most recently posted first."""

    sessions: tuple[SessionSummary, ...]
    limit: int  # at most this many are listed


@dataclass(frozen=True, kw_only=True)
class FramePrediction(Document):
    frame_index: int
    collision_probability: float
    uncertainty: float
    uncertain: bool


@dataclass(frozen=True, kw_only=True)
class SessionPredictions(Document):
    """What each frame of a session's window was answered, oldest first."""

    session_id: str
    window: WindowInfo
    predictions: tuple[FramePrediction, ...]


@dataclass(frozen=True, kw_only=True)
class ModelInfo(Document):
    name: str
    version: str
    sha256: str
    window: int
    config: dict[str, Any]
    reference: dict[str, Any] | None


@dataclass(frozen=True, kw_only=True)
class FieldError(Document):
    loc: tuple[str, ...]
    msg: str
    type: str


@dataclass(frozen=True, kw_only=True)
class Problem(Document):
    """An RFC 9457 problem document; its extensions (``last_frame_index``, ...) are in ``extra``."""

    type: str
    title: str
    status: int
    detail: str
    instance: str
    errors: tuple[FieldError, ...] | None = None


@functools.cache
def _fields(cls: type) -> tuple[tuple[str, Any], ...]:
    hints = typing.get_type_hints(cls)
    return tuple((f.name, hints[f.name]) for f in dataclasses.fields(cls) if f.name != "extra")


def _convert(hint: Any, value: Any) -> Any:
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        if value is None:
            return None
        (inner,) = (a for a in typing.get_args(hint) if a is not type(None))
        return _convert(inner, value)
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        return decode(hint, value)
    if origin is tuple:
        args = typing.get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v) for v in value)
        return tuple(_convert(a, v) for a, v in zip(args, value, strict=True))
    if hint is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)  # JSON writes 1.0 as 1
    return value


def decode(cls: type[T], data: Any) -> T:
    """``cls`` from a JSON object; unknown keys go to ``extra``.

    Raises:
        ResponseError: ``data`` is not an object, or lacks a field ``cls`` requires.
    """
    if not isinstance(data, Mapping):
        raise ResponseError(f"{cls.__name__}: expected a JSON object, got {type(data).__name__}")
    known = _fields(cls)
    names = {name for name, _ in known}
    try:
        values = {name: _convert(hint, data[name]) for name, hint in known if name in data}
        return cls(**values, extra={k: v for k, v in data.items() if k not in names})
    except (TypeError, ValueError) as exc:
        raise ResponseError(f"{cls.__name__}: {exc}") from None
