"""Detections to object features (paper eq. object_feature), anchors and the noise protocol.

A frame is what a detector sees in one image: pixel boxes with a category. The model sees
one 15-dim row per object, anchors first:

    f_i = [xL/W, yT/H, xR/W, yB/H, (xR - xL)/W, (yB - yT)/H, one_hot(category)]
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

# Category vocabulary in the paper's (and SPEC's) order; the one-hot index is the position here.
CATEGORIES: tuple[str, ...] = (
    "ego_car",
    "car",
    "moto",
    "bicycle",
    "ped",
    "lane",
    "light",
    "sign",
    "road",
)
CATEGORY_INDEX: dict[str, int] = {name: i for i, name in enumerate(CATEGORIES)}
NUM_GEOMETRY = 6
NO_TRACK = np.iinfo(np.int64).min  # ``track_id`` of anchors and untracked detections
FEATURE_DIM = NUM_GEOMETRY + len(CATEGORIES)  # 15


@dataclass(frozen=True)
class Anchor:
    """A fixed object the service inserts into every frame (ego car, lane references).

    ``box`` is ``(xL, yT, xR, yB)`` in normalised image coordinates, so one anchor set serves
    every resolution.
    """

    name: str
    category: str
    box: tuple[float, float, float, float]


def default_anchors() -> tuple[Anchor, ...]:
    """RS2G's anchors on a 1280x720 image, normalised: ego (540,620,740,720), lanes L/M/R."""
    return (
        Anchor("ego", "ego_car", (540 / 1280, 620 / 720, 740 / 1280, 720 / 720)),
        Anchor("lane_left", "lane", (0.0, 0.0, 0.0, 0.0)),
        Anchor("lane_middle", "lane", (0.5, 0.0, 0.5, 0.0)),
        Anchor("lane_right", "lane", (1.0, 0.0, 1.0, 0.0)),
    )


@dataclass(frozen=True)
class Detection:
    """One detected object: ``bbox`` is ``(xL, yT, xR, yB)`` in pixels of its image."""

    category: str
    bbox: tuple[float, float, float, float]
    track_id: int | None = None
    score: float | None = None


@dataclass
class Frame:
    """One image's detections. ``width``/``height`` are the image size in pixels."""

    width: int
    height: int
    detections: list[Detection] = field(default_factory=list)
    frame_index: int = 0
    timestamp: float | None = None


class FeatureError(ValueError):
    """A detection that cannot be turned into a feature row (unknown category, bad box)."""


def geometry(boxes: np.ndarray) -> np.ndarray:
    """Normalised boxes (M, 4) -> the six geometric features (M, 6): corners, width, height."""
    boxes = np.asarray(boxes, dtype=np.float32)
    wh = boxes[:, 2:4] - boxes[:, 0:2]  # (M, 2)
    return np.concatenate([boxes, wh], axis=1)


def detection_boxes(detections: Sequence[Detection]) -> np.ndarray:
    """Pixel boxes ``float64 (M, 4)`` of ``detections``; raises :class:`FeatureError` for a bbox
    that is not four finite numbers with ``xL <= xR`` and ``yT <= yB``."""
    if not detections:
        return np.zeros((0, 4))
    try:
        boxes = np.array([d.bbox for d in detections], dtype=np.float64)
    except (TypeError, ValueError) as exc:  # ragged or not numbers
        raise FeatureError("a bbox must be four numbers (xL, yT, xR, yB)") from exc
    if boxes.shape != (len(detections), 4):
        raise FeatureError(f"a bbox must be four numbers (xL, yT, xR, yB), not {boxes.shape[1:]}")
    ordered = (boxes[:, 2] >= boxes[:, 0]) & (boxes[:, 3] >= boxes[:, 1])  # False for NaN
    bad = np.flatnonzero(~(np.isfinite(boxes).all(axis=1) & ordered))
    if bad.size:
        k = int(bad[0])
        raise FeatureError(f"detections[{k}].bbox {boxes[k].tolist()} is not finite and ordered")
    return boxes


def category_indices(categories: Sequence[str]) -> np.ndarray:
    """One-hot positions ``int64 (M,)`` of ``categories``; raises :class:`FeatureError` if one is
    unknown."""
    try:
        return np.array([CATEGORY_INDEX[c] for c in categories], dtype=np.int64)
    except KeyError as exc:
        raise FeatureError(
            f"unknown category {exc.args[0]!r}; expected one of {list(CATEGORIES)}"
        ) from None


@dataclass(frozen=True)
class FrameBoxes:
    """A frame whose detections are columns, not objects: what a request body becomes.

    ``boxes`` are ``float64 (M, 4)`` pixels ``(xL, yT, xR, yB)`` (not clipped), ``categories``
    ``int64 (M,)`` indices into ``CATEGORIES``, ``track_ids`` ``int64 (M,)`` with ``NO_TRACK``
    for a detection without one.
    """

    width: int
    height: int
    boxes: np.ndarray
    categories: np.ndarray
    track_ids: np.ndarray
    frame_index: int = 0
    timestamp: float | None = None

    def __len__(self) -> int:
        return len(self.categories)

    @classmethod
    def from_frame(cls, frame: Frame) -> FrameBoxes:
        """Columns of ``frame``'s detections (raises :class:`FeatureError` for a bad one)."""
        detections = frame.detections
        return cls(
            frame.width,
            frame.height,
            detection_boxes(detections),
            category_indices([d.category for d in detections]),
            track_ids([d.track_id for d in detections]),
            frame.frame_index,
            frame.timestamp,
        )


def track_ids(ids: Sequence[int | None]) -> np.ndarray:
    """``int64 (M,)`` track ids, ``NO_TRACK`` where there is none."""
    return np.array([NO_TRACK if t is None else t for t in ids], dtype=np.int64)


_ONE_HOT = np.eye(len(CATEGORIES), dtype=np.float32)  # row k: the one-hot of category k
_ONE_HOT.flags.writeable = False


def object_features(boxes: np.ndarray, categories: np.ndarray) -> np.ndarray:
    """Feature rows (eq. object_feature) of normalised boxes ``(M, 4)`` and category indices
    ``(M,)`` -> ``float32 (M, 15)``; the same values as :func:`geometry` and one-hots."""
    rows = np.empty((len(categories), FEATURE_DIM), dtype=np.float32)
    rows[:, :4] = boxes
    np.subtract(rows[:, 2:4], rows[:, 0:2], out=rows[:, 4:6])  # width, height (float32)
    rows[:, NUM_GEOMETRY:] = _ONE_HOT[categories]
    return rows


def anchor_features(anchors: Sequence[Anchor]) -> np.ndarray:
    """Feature rows of ``anchors`` ``float32 (A, 15)``: the same in every frame."""
    boxes = np.array([a.box for a in anchors], dtype=np.float64).reshape(-1, 4)
    return object_features(boxes, category_indices([a.category for a in anchors]))


def box_features(frame: FrameBoxes, anchors: Sequence[Anchor] | np.ndarray) -> np.ndarray:
    """Features of one frame, anchors first; ``anchors`` may be their precomputed
    :func:`anchor_features` rows. Returns ``float32 (A + M, 15)``."""
    if frame.width <= 0 or frame.height <= 0:
        raise FeatureError(f"image size must be positive, got {frame.width}x{frame.height}")
    scale = np.array([frame.width, frame.height, frame.width, frame.height], dtype=np.float64)
    rows = anchors if isinstance(anchors, np.ndarray) else anchor_features(anchors)
    return np.concatenate([rows, object_features(frame.boxes / scale, frame.categories)])


def frame_features(frame: Frame, anchors: Sequence[Anchor]) -> np.ndarray:
    """Features of one frame, anchors first.

    Args:
        frame (Frame): the detections, boxes in pixels of ``frame.width`` x ``frame.height``.
        anchors (Sequence[Anchor]): objects inserted before the detections.

    Returns:
        ``float32`` array of shape ``(len(anchors) + len(frame.detections), 15)``.
    """
    if frame.width <= 0 or frame.height <= 0:
        raise FeatureError(f"image size must be positive, got {frame.width}x{frame.height}")
    return box_features(FrameBoxes.from_frame(frame), anchors)


def add_box_noise(
    features: np.ndarray,
    sigma: float,
    rng: np.random.Generator,
    mask: np.ndarray | None = None,
) -> np.ndarray:
    """The robustness protocol of paper App. D: Gaussian noise on the four box coordinates.

    .. math::
        \\tilde{x} = \\mathrm{clip}(x + \\epsilon, 0, 1), \\quad \\epsilon \\sim N(0, \\sigma^2)

    where :math:`x` is the normalised ``[xL, yT, xR, yB]``; width and height are recomputed
    from the perturbed corners and the one-hot part is untouched.

    Args:
        features (np.ndarray): object features of shape ``(..., 15)``.
        sigma (float): noise standard deviation in normalised units.
        rng (np.random.Generator): the source of noise (seed it for reproducible tables).
        mask (np.ndarray, optional): boolean ``(...)``; only rows where it is true are
            perturbed, e.g. detections but not anchors or padding (default: all rows).

    Returns:
        A new array of the same shape and dtype.
    """
    out = np.array(features, copy=True)
    if sigma <= 0:
        return out
    noisy = np.clip(out[..., :4] + rng.normal(0.0, sigma, size=out[..., :4].shape), 0.0, 1.0)
    noisy_geom = geometry(noisy.reshape(-1, 4)).reshape(*out.shape[:-1], NUM_GEOMETRY)
    keep = np.ones(out.shape[:-1], dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    out[..., :NUM_GEOMETRY] = np.where(keep[..., None], noisy_geom, out[..., :NUM_GEOMETRY])
    return out
