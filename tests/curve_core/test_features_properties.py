"""Properties of the feature code (``curve_core/features.py``) over generated frames.

Derandomized (the same examples every run), no example database, a bounded number of examples
and a per-example deadline, so the module stays a few seconds and reproducible.
"""

from __future__ import annotations

import math
from datetime import timedelta

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from curve_core.features import (
    CATEGORIES,
    CATEGORY_INDEX,
    FEATURE_DIM,
    NUM_GEOMETRY,
    Detection,
    FeatureError,
    Frame,
    add_box_noise,
    default_anchors,
    frame_features,
)

PROPERTY = settings(max_examples=60, deadline=timedelta(seconds=1), derandomize=True, database=None)
ANCHOR_SETS = st.sampled_from([(), default_anchors()])
F32_ATOL = 1e-6  # features are float32 of float64 ratios in [0, 1]


@st.composite
def boxes_in(draw: st.DrawFn, width: int, height: int) -> tuple[float, float, float, float]:
    """An ordered box inside a ``width`` x ``height`` image (degenerate boxes included)."""
    xs = sorted(draw(st.lists(st.floats(0, width), min_size=2, max_size=2)))
    ys = sorted(draw(st.lists(st.floats(0, height), min_size=2, max_size=2)))
    return (xs[0], ys[0], xs[1], ys[1])


@st.composite
def frames(draw: st.DrawFn, max_detections: int = 12) -> Frame:
    """A valid frame: a positive image size, known categories, ordered boxes inside it."""
    width, height = draw(st.integers(1, 4096)), draw(st.integers(1, 4096))
    detection = st.builds(Detection, st.sampled_from(CATEGORIES), boxes_in(width, height))
    return Frame(width, height, draw(st.lists(detection, max_size=max_detections)))


def _detection_rows(frame: Frame, anchors: tuple) -> np.ndarray:
    return frame_features(frame, anchors)[len(anchors) :]


@PROPERTY
@given(frame=frames(), anchors=ANCHOR_SETS)
def test_a_valid_frame_gives_finite_float32_rows_of_the_documented_shape(
    frame: Frame, anchors: tuple
) -> None:
    features = frame_features(frame, anchors)
    assert features.shape == (len(anchors) + len(frame.detections), FEATURE_DIM)
    assert features.dtype == np.float32
    assert np.isfinite(features).all()


@PROPERTY
@given(frame=frames())
def test_geometry_is_the_normalised_box_its_width_and_height(frame: Frame) -> None:
    rows = _detection_rows(frame, ())
    scale = [frame.width, frame.height, frame.width, frame.height]
    expected = np.array([d.bbox for d in frame.detections]).reshape(-1, 4) / scale
    np.testing.assert_allclose(rows[:, :4], expected, atol=F32_ATOL)
    assert (rows[:, :4] >= 0).all() and (rows[:, :4] <= 1).all()
    np.testing.assert_allclose(rows[:, 4], rows[:, 2] - rows[:, 0], atol=F32_ATOL)
    np.testing.assert_allclose(rows[:, 5], rows[:, 3] - rows[:, 1], atol=F32_ATOL)
    assert (rows[:, 4:6] >= -F32_ATOL).all()  # an ordered box never has a negative size


@PROPERTY
@given(frame=frames(), anchors=ANCHOR_SETS)
def test_each_row_is_one_hot_at_its_category(frame: Frame, anchors: tuple) -> None:
    features = frame_features(frame, anchors)
    categories = [a.category for a in anchors] + [d.category for d in frame.detections]
    onehot = features[:, NUM_GEOMETRY:]
    np.testing.assert_array_equal(onehot.sum(axis=1), np.ones(len(categories)))
    assert onehot.argmax(axis=1).tolist() == [CATEGORY_INDEX[c] for c in categories]


@PROPERTY
@given(frame=frames(), data=st.data())
def test_anchor_rows_do_not_depend_on_the_detections_or_the_image_size(
    frame: Frame, data: st.DataObject
) -> None:
    anchors = default_anchors()
    other = data.draw(frames())
    np.testing.assert_array_equal(
        frame_features(frame, anchors)[: len(anchors)],
        frame_features(other, anchors)[: len(anchors)],
    )


@PROPERTY
@given(frame=frames(), anchors=ANCHOR_SETS, data=st.data())
def test_permuting_detections_permutes_their_rows_and_keeps_the_anchors(
    frame: Frame, anchors: tuple, data: st.DataObject
) -> None:
    order = data.draw(st.permutations(range(len(frame.detections))))
    shuffled = Frame(frame.width, frame.height, [frame.detections[k] for k in order])
    before, after = frame_features(frame, anchors), frame_features(shuffled, anchors)
    np.testing.assert_array_equal(after[: len(anchors)], before[: len(anchors)])
    np.testing.assert_array_equal(after[len(anchors) :], before[len(anchors) :][list(order)])


@PROPERTY
@given(frame=frames(), factor=st.integers(2, 8))
def test_features_do_not_change_when_image_and_boxes_are_scaled_together(
    frame: Frame, factor: int
) -> None:
    scaled = Frame(
        frame.width * factor,
        frame.height * factor,
        [Detection(d.category, tuple(v * factor for v in d.bbox)) for d in frame.detections],
    )
    np.testing.assert_allclose(
        frame_features(scaled, default_anchors()),
        frame_features(frame, default_anchors()),
        atol=F32_ATOL,
    )


def _reversed(box: tuple[float, ...], axis: int) -> tuple[float, ...]:
    """``box`` with its ``axis`` (0: x, 1: y) corners swapped, pulled apart (strictly reversed)."""
    lo, hi = box[axis], box[axis + 2]
    out = list(box)
    out[axis], out[axis + 2] = hi + 1.0, lo
    return tuple(out)


@st.composite
def bad_boxes(draw: st.DrawFn) -> tuple:
    """A bbox no feature row can come from: reversed, non-finite, or not four numbers."""
    box = draw(boxes_in(640, 480))
    kind = draw(st.sampled_from(["reversed_x", "reversed_y", "non_finite", "length", "text"]))
    if kind in ("reversed_x", "reversed_y"):
        return _reversed(box, 0 if kind == "reversed_x" else 1)
    if kind == "non_finite":
        position = draw(st.integers(0, 3))
        value = draw(st.sampled_from([math.nan, math.inf, -math.inf]))
        return tuple(value if k == position else v for k, v in enumerate(box))
    if kind == "length":
        return (box * 2)[: draw(st.sampled_from([0, 1, 2, 3, 5, 8]))]
    return (*box[:3], "wide")


@PROPERTY
@given(frame=frames(max_detections=4), bad=bad_boxes(), data=st.data())
def test_an_invalid_box_raises_feature_error_and_nothing_else(
    frame: Frame, bad: tuple, data: st.DataObject
) -> None:
    position = data.draw(st.integers(0, len(frame.detections)))
    detections = list(frame.detections)
    detections.insert(position, Detection("car", bad))  # type: ignore[arg-type]
    with pytest.raises(FeatureError):
        frame_features(Frame(640, 480, detections), default_anchors())


@PROPERTY
@given(
    frame=frames(max_detections=4),
    category=st.text(max_size=12).filter(lambda c: c not in CATEGORY_INDEX),
)
def test_an_unknown_category_raises_feature_error(frame: Frame, category: str) -> None:
    detections = [*frame.detections, Detection(category, (0.0, 0.0, 1.0, 1.0))]
    with pytest.raises(FeatureError, match="unknown category"):
        frame_features(Frame(frame.width, frame.height, detections), ())


@PROPERTY
@given(width=st.integers(-4096, 4096), height=st.integers(-4096, 0))
def test_a_non_positive_image_size_raises_feature_error(width: int, height: int) -> None:
    for w, h in ((width, height), (height, abs(width) + 1)):
        with pytest.raises(FeatureError, match="image size"):
            frame_features(Frame(w, h, []), default_anchors())


@PROPERTY
@given(
    frame=frames(),
    sigma=st.floats(0.0, 1.0),
    seed=st.integers(0, 2**32 - 1),
    data=st.data(),
)
def test_box_noise_clips_corners_recomputes_size_and_keeps_the_rest(
    frame: Frame, sigma: float, seed: int, data: st.DataObject
) -> None:
    features = frame_features(frame, default_anchors())
    mask = np.array(
        data.draw(st.lists(st.booleans(), min_size=len(features), max_size=len(features)))
    )
    noisy = add_box_noise(features, sigma, np.random.default_rng(seed), mask)
    assert noisy.shape == features.shape and noisy.dtype == features.dtype
    assert (noisy[:, :4] >= 0).all() and (noisy[:, :4] <= 1).all()
    np.testing.assert_allclose(noisy[:, 4], noisy[:, 2] - noisy[:, 0], atol=F32_ATOL)
    np.testing.assert_allclose(noisy[:, 5], noisy[:, 3] - noisy[:, 1], atol=F32_ATOL)
    np.testing.assert_array_equal(noisy[:, NUM_GEOMETRY:], features[:, NUM_GEOMETRY:])
    np.testing.assert_array_equal(noisy[~mask], features[~mask])
