"""What the detector reports: road users' boxes made noisy, missed, and drawn as pixel frames.

A :class:`Scene` holds normalised boxes per object and frame (:class:`Track`), so one scene can
be shown at any resolution; :func:`render` turns it into ``curve_core`` frames with whole-pixel
boxes, as a detector reports them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from curve_core.features import Detection, Frame
from curve_lab.behaviour.camera import Camera, occluded

DT = 0.1  # seconds per frame (10 Hz)
RESOLUTIONS: tuple[tuple[int, int], ...] = (
    (128, 72),
    (320, 180),
    (640, 360),
    (1280, 720),
    (1600, 900),
    (1920, 1080),
)
OCCLUSION_LIMIT = 0.75  # a box more than this fraction hidden behind one nearer box is dropped
MIN_BOX_PX = 1.0


@dataclass(frozen=True)
class DetectorNoise:
    """Box-edge jitter (std: ``jitter_rel`` of the box plus ``jitter_frac`` of the image width)
    and the probability ``dropout`` that a visible object is missed in a frame."""

    jitter_rel: float = 0.02
    jitter_frac: float = 0.0015
    dropout: float = 0.02


DEFAULT_NOISE = DetectorNoise()


@dataclass(frozen=True)
class Track:
    """One object as the detector reports it: ``boxes (T, 4)`` normalised ``(xL, yT, xR, yB)``
    and ``present (T,)``, the frames in which it is detected."""

    category: str
    track_id: int
    boxes: np.ndarray
    present: np.ndarray


@dataclass(frozen=True)
class Scene:
    """A window of detections in normalised coordinates, and the resolution it is shown at."""

    family: str
    risky: bool
    width: int
    height: int
    window: int  # frames T
    tracks: tuple[Track, ...]

    def with_tracks(self, tracks: tuple[Track, ...]) -> Scene:
        """The same scene with ``tracks`` instead of its own."""
        return replace(self, tracks=tracks)


def observe(
    categories: Sequence[str],
    lateral: np.ndarray,
    distance: np.ndarray,
    dims: np.ndarray,
    rng: np.random.Generator,
    noise: DetectorNoise,
    camera: Camera,
) -> tuple[Track, ...]:
    """Tracks of ``K`` objects at ``lateral`` / ``distance (T, K)`` from the camera, of
    ``dims (K, 3)``: projected, occlusion-culled, jittered, with misses.

    Track ids are ``1..K`` in order; the noise is drawn for every object and frame, visible or
    not, so equally seeded scenes share it.
    """
    boxes, visible = camera.project(lateral, distance, dims)
    visible &= ~occluded(boxes, distance, visible, OCCLUSION_LIMIT)
    size = boxes[..., 2:] - boxes[..., :2]  # (T, K, 2)
    sigma = noise.jitter_rel * size + noise.jitter_frac * np.array([1.0, camera.aspect])
    jitter = rng.standard_normal(boxes.shape) * np.concatenate([sigma, sigma], axis=-1)
    missed = rng.random(visible.shape) < noise.dropout
    noisy = boxes + jitter
    noisy = np.concatenate(
        [np.minimum(noisy[..., :2], noisy[..., 2:]), np.maximum(noisy[..., :2], noisy[..., 2:])],
        axis=-1,
    )
    noisy = np.clip(noisy, 0.0, 1.0)
    return tuple(
        Track(category, k + 1, noisy[:, k], visible[:, k] & ~missed[:, k])
        for k, category in enumerate(categories)
    )


def render(scene: Scene, width: int | None = None, height: int | None = None) -> list[Frame]:
    """``scene`` as ``T`` detector frames at its own resolution, or at ``width`` x ``height``.

    Boxes are whole pixels clipped to the image; a box narrower or lower than one pixel is not
    reported.
    """
    w, h = width or scene.width, height or scene.height
    scale = np.array([w, h, w, h], dtype=np.float64)
    limit = scale[:2]
    frames = [Frame(w, h, [], k, round(k * DT, 6)) for k in range(scene.window)]
    for track in scene.tracks:
        pixels = np.rint(track.boxes * scale)
        pixels[:, :2] = np.clip(pixels[:, :2], 0, limit)
        pixels[:, 2:] = np.clip(pixels[:, 2:], 0, limit)
        size = pixels[:, 2:] - pixels[:, :2]
        shown = track.present & (size >= MIN_BOX_PX).all(axis=1)
        for k in np.flatnonzero(shown):
            xl, yt, xr, yb = (float(v) for v in pixels[k])
            frames[k].detections.append(Detection(track.category, (xl, yt, xr, yb), track.track_id))
    return frames
