"""Edits that leave a scene's risk unchanged: light/sign objects, detection order, track ids and
sub-pixel jitter (the resolution is :func:`curve_lab.behaviour.scenes.render`'s argument).

Clutter objects are small light/sign boxes in the upper half of the image, fixed in it
(persistent) or detected in each frame with some probability (flickering).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from curve_core.features import Detection, Frame
from curve_lab.behaviour.detector import Scene, Track

CLUTTER_CATEGORIES = ("light", "sign")
CLUTTER_FIRST_ID = 1000  # track ids of clutter objects start here (agents count from 1)


def is_clutter(track: Track) -> bool:
    """Whether ``track`` is a light/sign object."""
    return track.category in CLUTTER_CATEGORIES


def _centred(rng: np.random.Generator, width: float, height: float) -> np.ndarray:
    """A normalised ``(4,)`` box of that size at a random place in the upper half."""
    cx, cy = rng.uniform(0.05, 0.95), rng.uniform(0.08, 0.5)
    box = [cx - width / 2, cy - height / 2, cx + width / 2, cy + height / 2]
    return np.clip(np.array(box), 0.0, 1.0)


def _clutter_box(rng: np.random.Generator, category: str, aspect: float) -> np.ndarray:
    """A normalised ``(4,)`` box: 3-9 % of the image high, lights 0.4 as wide as high."""
    h = rng.uniform(0.03, 0.09)
    return _centred(rng, (0.4 if category == "light" else 1.0) * h / aspect, h)


def clutter_tracks(
    rng: np.random.Generator,
    count: int,
    window: int,
    aspect: float,
    presence: float = 1.0,
    first_id: int = CLUTTER_FIRST_ID,
) -> tuple[Track, ...]:
    """``count`` light/sign objects over ``window`` frames, each detected in a frame with
    probability ``presence`` (1: persistent) and in at least one frame; ids from ``first_id``."""
    tracks = []
    for k in range(count):
        category = CLUTTER_CATEGORIES[int(rng.integers(2))]
        box = _clutter_box(rng, category, aspect)
        present = rng.random(window) < presence
        present[int(rng.integers(window))] = True
        tracks.append(Track(category, first_id + k, np.tile(box, (window, 1)), present))
    return tuple(tracks)


def add_clutter(scene: Scene, rng: np.random.Generator, count: int, presence: float = 1.0) -> Scene:
    """``scene`` with ``count`` more light/sign objects (see :func:`clutter_tracks`)."""
    first = CLUTTER_FIRST_ID + sum(is_clutter(t) for t in scene.tracks)
    aspect = scene.width / scene.height
    added = clutter_tracks(rng, count, scene.window, aspect, presence, first)
    return scene.with_tracks(scene.tracks + added)


def remove_clutter(scene: Scene, rng: np.random.Generator, keep: int) -> Scene:
    """``scene`` with only ``keep`` of its light/sign objects, chosen at random."""
    clutter = [k for k, t in enumerate(scene.tracks) if is_clutter(t)]
    kept = set(rng.choice(clutter, size=min(keep, len(clutter)), replace=False).tolist())
    tracks = tuple(t for k, t in enumerate(scene.tracks) if not is_clutter(t) or k in kept)
    return scene.with_tracks(tracks)


def move_clutter(scene: Scene, rng: np.random.Generator) -> Scene:
    """``scene`` with each light/sign object moved to a new place (same size and frames)."""
    tracks = []
    for track in scene.tracks:
        if is_clutter(track):
            width, height = track.boxes[0, 2:] - track.boxes[0, :2]
            box = _centred(rng, width, height)
            track = replace(track, boxes=np.tile(box, (scene.window, 1)))
        tracks.append(track)
    return scene.with_tracks(tuple(tracks))


def _with_detections(frame: Frame, detections: list[Detection]) -> Frame:
    return Frame(frame.width, frame.height, detections, frame.frame_index, frame.timestamp)


def shuffle_detections(frames: list[Frame], rng: np.random.Generator) -> list[Frame]:
    """``frames`` with each frame's detections in a random order."""
    return [
        _with_detections(f, [f.detections[i] for i in rng.permutation(len(f.detections))])
        for f in frames
    ]


def renumber_tracks(frames: list[Frame], rng: np.random.Generator) -> list[Frame]:
    """``frames`` with every track id replaced by another (one-to-one, the same in every frame)."""
    ids = sorted({d.track_id for f in frames for d in f.detections if d.track_id is not None})
    new = rng.choice(1_000_000, size=len(ids), replace=False)
    mapping = {old: int(n) for old, n in zip(ids, new, strict=True)}
    return [
        _with_detections(
            f,
            [
                replace(d, track_id=None if d.track_id is None else mapping[d.track_id])
                for d in f.detections
            ],
        )
        for f in frames
    ]


def subpixel_jitter(
    frames: list[Frame], rng: np.random.Generator, amplitude_px: float = 0.5
) -> list[Frame]:
    """``frames`` with every box corner moved by up to ``amplitude_px`` pixels (uniform), kept
    ordered and inside the image."""
    out = []
    for f in frames:
        detections = []
        for d in f.detections:
            xl, yt, xr, yb = np.asarray(d.bbox) + rng.uniform(-amplitude_px, amplitude_px, 4)
            xl, xr = sorted((float(np.clip(xl, 0, f.width)), float(np.clip(xr, 0, f.width))))
            yt, yb = sorted((float(np.clip(yt, 0, f.height)), float(np.clip(yb, 0, f.height))))
            detections.append(replace(d, bbox=(xl, yt, xr, yb)))
        out.append(_with_detections(f, detections))
    return out
