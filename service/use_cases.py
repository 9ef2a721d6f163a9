"""The use cases the routes call: post a frame into a session's window, predict a window sent
whole. Both take the core's ``FrameBoxes`` (what ``FrameIn.to_boxes`` gives) and answer a
:class:`WindowPrediction`."""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator, Sequence
from dataclasses import dataclass

from curve_core.features import FrameBoxes
from service.drain import Drain
from service.engine import Engine
from service.errors import FrameOutOfOrder, InferenceTimeout, InvalidInput, ShuttingDown
from service.inference.inputs import PreparedFrame
from service.inference.runner import JobResult
from service.records import GraphFrame, History
from service.store.base import SessionState, SessionStore


@dataclass(frozen=True)
class WindowPrediction:
    """A prediction over a window of frames (oldest first); ``frames`` are the window's."""

    frames: tuple[GraphFrame, ...]
    collision_probability: float
    uncertainty: float
    shift_score: float | None
    uncertain: bool

    @property
    def last(self) -> GraphFrame:
        return self.frames[-1]


def _graph_frame(prepared: PreparedFrame, result: JobResult, k: int) -> GraphFrame:
    return GraphFrame(
        frame_index=prepared.frame_index,
        timestamp=prepared.timestamp,
        width=prepared.width,
        height=prepared.height,
        nodes=prepared.nodes,
        edges=result.edges[k],
        embedding=result.embeddings[k],
        shift=float(result.frame_shifts[k]),
    )


@contextlib.asynccontextmanager
async def _deadline(deadline: float | None, retry_after_s: int) -> AsyncIterator[asyncio.Timeout]:
    """Everything inside, lock wait included, ends by ``deadline`` (None: never) or is undone
    (503); the caller may lift the deadline (``reschedule(None)``) for a step that must finish."""
    try:
        async with asyncio.timeout_at(deadline) as timeout:
            yield timeout
    except TimeoutError:
        raise InferenceTimeout(
            "no answer within the request's deadline (CURVE_REQUEST_TIMEOUT_S or "
            "X-Request-Timeout); the frame was not applied",
            retry_after_s=retry_after_s,
        ) from None


def _admit_during_drain(drain: Drain | None, retry_after_s: int) -> None:
    """A draining process starts no session: it would be lost with the process."""
    if drain is not None and drain.draining:
        raise ShuttingDown(
            "the server is shutting down and starts no new session; retry (another instance, "
            "or this one restarted, takes it)",
            retry_after_s=retry_after_s,
        )


async def post_frame(
    store: SessionStore,
    engine: Engine,
    session_id: str,
    frame: FrameBoxes,
    deadline: float | None = None,
    drain: Drain | None = None,
) -> WindowPrediction:
    """Add one frame to a session (creating it) and predict over its window.

    Only the new frame is encoded; the frames before it contribute their cached embeddings.
    Nothing is written unless every step before the store's ``put`` (the last, and atomic)
    succeeds by ``deadline`` (event-loop time); a ``put`` once started is not cut by the
    deadline, so a 503 ``inference-timeout`` always means the frame was not applied. A step
    cancelled before its ``put`` (its client went away, the drain's grace ended) writes nothing.

    Raises:
        InvalidInput: the frame breaks a limit (before the session is touched).
        FrameOutOfOrder: ``frame_index`` is not above the session's last one.
        ShuttingDown: a new session while ``drain`` is draining (existing ones are served).
        SessionBusy, SessionCapacityExceeded, Overloaded, InferenceTimeout: retry later.
    """
    prepared = engine.prepare(frame)
    async with _deadline(deadline, engine.retry_after_s) as timeout, store.lock(session_id):
        state = await store.get_window(session_id)  # the embeddings, not the graphs
        if state is not None and frame.frame_index <= state.last_frame_index:
            raise FrameOutOfOrder(
                f"frame_index {frame.frame_index} is not after the session's last frame "
                f"{state.last_frame_index}",
                extensions={"last_frame_index": state.last_frame_index},
            )
        reserved = state is None
        if reserved:
            _admit_during_drain(drain, engine.retry_after_s)
            await store.reserve(session_id)
            state = SessionState.new(session_id, store.now())
        try:
            result = await engine.infer([prepared.features], state.history(engine.window))
            prediction_state = state.with_frame(
                _graph_frame(prepared, result, 0),
                engine.window,
                probability=result.probability,
                uncertainty=result.uncertainty,
                uncertain=result.uncertain,
                now=store.now(),
            )
            # A started write is let finish: a network store may apply a put it was interrupted
            # in, and the 503 of the deadline says the frame was not applied.
            timeout.reschedule(None)
            await store.put(prediction_state)
        except BaseException:
            # The first frame failed: its admitted slot goes back (a put applied after all
            # has taken the slot already, and the release then changes nothing).
            if reserved:
                await store.release(session_id)
            raise
    return WindowPrediction(
        frames=prediction_state.frames,
        collision_probability=result.probability,
        uncertainty=result.uncertainty,
        shift_score=result.shift_score,
        uncertain=result.uncertain,
    )


async def predict_window(
    engine: Engine, frames: Sequence[FrameBoxes], deadline: float | None = None
) -> WindowPrediction:
    """Stateless: encode 1..T frames (strictly increasing ``frame_index``) and predict."""
    if not 1 <= len(frames) <= engine.window:
        raise InvalidInput(f"frames must hold 1 to {engine.window} frames, got {len(frames)}")
    for k in range(1, len(frames)):
        if frames[k].frame_index <= frames[k - 1].frame_index:
            raise InvalidInput(
                f"frames[{k}].frame_index {frames[k].frame_index} is not above "
                f"frames[{k - 1}].frame_index {frames[k - 1].frame_index}"
            )
    prepared = [engine.prepare(f) for f in frames]
    async with _deadline(deadline, engine.retry_after_s):
        result = await engine.infer([p.features for p in prepared], History.empty())
    return WindowPrediction(
        frames=tuple(_graph_frame(p, result, k) for k, p in enumerate(prepared)),
        collision_probability=result.probability,
        uncertainty=result.uncertainty,
        shift_score=result.shift_score,
        uncertain=result.uncertain,
    )
