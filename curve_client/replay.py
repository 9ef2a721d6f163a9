"""``curve replay``: post a generated sequence or a DoTA clip to a running server, frame by frame.

Frames come from :mod:`curve_lab.sim` (``--preset``), :mod:`curve_lab.dota`
(``--dota``) or a JSON file of API frame objects (``--frames``). Each answer becomes one line
of output: frame index, collision probability, uncertainty, the ``uncertain`` flag, the
number of kept edges, the window's fill and the request's round trip; a summary line ends it.
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx

from curve_core.features import Frame
from curve_core.frame_json import frame_from_json, frame_to_json

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ReplayedFrame:
    frame_index: int
    collision_probability: float
    uncertainty: float
    uncertain: bool
    edges: int
    window_frames: int
    latency_ms: float  # request round trip as the client saw it

    def line(self) -> str:
        return (
            f"{self.frame_index:6d}  p={self.collision_probability:.4f}  "
            f"u={self.uncertainty:.4f}  uncertain={str(self.uncertain).lower():5s}  "
            f"edges={self.edges:3d}  window={self.window_frames}  rtt={self.latency_ms:.1f}ms"
        )


def latency_summary(results: Sequence[ReplayedFrame]) -> str:
    """``n``, median, 95th percentile and maximum round trip of a replay."""
    if not results:
        return "no frames"
    ms = sorted(r.latency_ms for r in results)
    p95 = ms[min(len(ms) - 1, round(0.95 * (len(ms) - 1)))]
    return (
        f"{len(ms)} frames, rtt p50 {ms[len(ms) // 2]:.1f} ms, p95 {p95:.1f} ms, "
        f"max {ms[-1]:.1f} ms"
    )


def replay(
    client: httpx.Client,
    session_id: str,
    frames: Iterable[Frame],
    *,
    on_frame: Callable[[ReplayedFrame], None] | None = None,
    delete_after: bool = True,
) -> list[ReplayedFrame]:
    """Post ``frames`` in order to ``/v1/sessions/{session_id}/frames`` and collect the answers.

    Raises:
        httpx.HTTPStatusError: the server refused a frame (its problem document is logged).
    """
    results = []
    # Start from a clean session: a replay of the same clip restarts its frame indices.
    client.delete(f"/v1/sessions/{session_id}")
    for frame in frames:
        started = time.perf_counter()
        response = client.post(f"/v1/sessions/{session_id}/frames", json=frame_to_json(frame))
        latency_ms = (time.perf_counter() - started) * 1000.0
        if response.is_error:
            log.error("frame %d refused: %s", frame.frame_index, response.text)
            response.raise_for_status()
        body = response.json()
        result = ReplayedFrame(
            frame_index=body["frame_index"],
            collision_probability=body["collision_probability"],
            uncertainty=body["uncertainty"],
            uncertain=body["uncertain"],
            edges=len(body["graph"]["edges"]) if body.get("graph") else 0,
            window_frames=body["window"]["frames"],
            latency_ms=latency_ms,
        )
        results.append(result)
        if on_frame is not None:
            on_frame(result)
    if delete_after:
        client.delete(f"/v1/sessions/{session_id}")
    return results


def sim_frames(preset: str, seed: int, index: int) -> tuple[list[Frame], str]:
    """Sequence ``index`` of the generator's ``preset`` at ``seed``, and a description."""
    from curve_lab.sim import generate_sequences, get_preset

    sequences = generate_sequences(get_preset(preset, seed=seed, num_sequences=index + 1))
    sequence = sequences[index]
    return list(sequence.frames), f"{preset} seed={seed} #{index} label={sequence.label}"


def dota_frames(name: str) -> tuple[list[Frame], str]:
    """The DoTA clip called ``name`` (see ``curve_lab.dota.load_clips``)."""
    from curve_lab.dota import load_clips

    clips = load_clips()
    for clip in clips:
        if clip.name == name:
            return list(clip.frames), f"dota {clip.name} ego_involve={clip.ego_involve}"
    names = ", ".join(sorted(c.name for c in clips)[:10])
    raise ValueError(f"no DoTA clip {name!r}; some names: {names}")


def file_frames(path: Path) -> tuple[list[Frame], str]:
    """Frames from a JSON file: a list of API frame objects, or ``{"frames": [...]}``."""
    data = json.loads(path.read_text())
    items: Sequence[dict[str, Any]] = data["frames"] if isinstance(data, dict) else data
    return [frame_from_json(item) for item in items], str(path)
