"""``curve replay``: post a generated sequence or a DoTA clip to a running server, frame by frame.

Frames come from :mod:`curve_lab.sim` (``--preset``), :mod:`curve_lab.dota`
(``--dota``) or a file (``--frames``): a JSON list of API frame objects, or the JSON lines of
``curve sim --out`` (``--index`` picks the sequence). Each answer becomes one line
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

from curve_client.client import CurveClient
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
    client: CurveClient,
    session_id: str,
    frames: Iterable[Frame],
    *,
    on_frame: Callable[[ReplayedFrame], None] | None = None,
    delete_after: bool = True,
) -> list[ReplayedFrame]:
    """Post ``frames`` in order to the session ``session_id`` and collect the answers.

    Raises:
        ProblemError: the server refused a frame (after the client's retries).
    """
    results = []
    # Start from a clean session: a replay of the same clip restarts its frame indices.
    client.delete(session_id, missing_ok=True)
    for frame in frames:
        started = time.perf_counter()
        answer = client.post_frame(session_id, frame_to_json(frame))
        latency_ms = (time.perf_counter() - started) * 1000.0
        result = ReplayedFrame(
            frame_index=answer.frame_index,
            collision_probability=answer.collision_probability,
            uncertainty=answer.uncertainty,
            uncertain=answer.uncertain,
            edges=len(answer.graph.edges) if answer.graph is not None else 0,
            window_frames=answer.window.frames,
            latency_ms=latency_ms,
        )
        results.append(result)
        if on_frame is not None:
            on_frame(result)
    if delete_after:
        client.delete(session_id, missing_ok=True)
    return results


def sim_frames(preset: str, seed: int, index: int) -> tuple[list[Frame], str]:
    """Sequence ``index`` of the generator's ``preset`` at ``seed``, and a description.

    Raises:
        ValueError: an unknown preset, or a negative index.
    """
    from curve_lab.sim import generate_sequences, get_preset

    if index < 0:
        raise ValueError(f"--index must be 0 or more, got {index}")
    try:
        config = get_preset(preset, seed=seed, num_sequences=index + 1)
    except KeyError as exc:
        raise ValueError(exc.args[0]) from None
    sequence = generate_sequences(config)[index]
    return list(sequence.frames), f"{preset} seed={seed} #{index} label={sequence.label}"


def dota_frames(name: str) -> tuple[list[Frame], str]:
    """The DoTA clip called ``name`` (see ``curve_lab.dota.load_clips``).

    Raises:
        ValueError: no clips directory, or no clip of that name (the message says where to look).
    """
    from curve_lab.dota import ENV_VAR, default_directory, load_clips

    try:
        clips = load_clips()
    except FileNotFoundError:
        raise ValueError(
            f"no DoTA clips at {default_directory() / 'clips'}: set {ENV_VAR} to the directory "
            "that holds clips/ and INDEX.json"
        ) from None
    for clip in clips:
        if clip.name == name:
            return list(clip.frames), f"dota {clip.name} ego_involve={clip.ego_involve}"
    names = sorted(c.name for c in clips)
    raise ValueError(
        f"no DoTA clip {name!r}: the {len(names)} clips are the file names (without .json) in "
        f"{default_directory() / 'clips'}, e.g. {', '.join(names[:3])}"
    )


def file_frames(path: Path, index: int = 0) -> tuple[list[Frame], str]:
    """Frames from a file: a JSON list of API frame objects, ``{"frames": [...]}``, or the JSON
    lines ``curve sim --out`` writes (one sequence a line; ``index`` picks which).

    Raises:
        ValueError: the file is missing or none of these (the message says what is wrong).
    """
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ValueError(f"cannot read {path}: {exc.strerror}") from None
    what = str(path)
    try:
        data: Any = json.loads(text)
    except json.JSONDecodeError as exc:
        data, what = _json_line(path, text, index, exc), f"{path} #{index}"
    if isinstance(data, dict) and "label" in data:  # a line of `curve sim --out`
        if index and what == str(path):
            raise ValueError(f"{path} has 1 sequence: --index 0, not {index}")
        what += f" label={data['label']}"
    items = data.get("frames") if isinstance(data, dict) else data
    if not isinstance(items, list):
        raise ValueError(f'{path}: expected a list of frames, {{"frames": [...]}} or JSON lines')
    frames = []
    for k, item in enumerate(items):
        try:
            frames.append(frame_from_json(item))
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{path}: frame {k} is not an API frame object ({exc!r})") from None
    return frames, what


def _json_line(path: Path, text: str, index: int, error: json.JSONDecodeError) -> Any:
    """Line ``index`` of a JSON-lines file (blank lines skipped)."""
    try:
        sequences = [json.loads(line) for line in text.splitlines() if line.strip()]
    except json.JSONDecodeError:
        raise ValueError(f"{path} is neither JSON nor JSON lines: {error}") from None
    if not 0 <= index < len(sequences):
        raise ValueError(
            f"{path} has {len(sequences)} sequences: --index 0 to {len(sequences) - 1}, not {index}"
        )
    return sequences[index]
