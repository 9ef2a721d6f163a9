import numpy as np
import pytest

from curve_core.features import (
    CATEGORIES,
    FEATURE_DIM,
    Detection,
    FeatureError,
    Frame,
    add_box_noise,
    default_anchors,
    frame_features,
)


def test_category_vocabulary_is_the_papers_order() -> None:
    assert CATEGORIES == (
        "ego_car", "car", "moto", "bicycle", "ped", "lane", "light", "sign", "road"
    )  # fmt: skip
    assert FEATURE_DIM == 15


def test_frame_features_hand_computed() -> None:
    frame = Frame(200, 100, [Detection("ped", (20, 10, 60, 90))])
    f = frame_features(frame, anchors=())
    expected = [0.1, 0.1, 0.3, 0.9, 0.2, 0.8, 0, 0, 0, 0, 1, 0, 0, 0, 0]  # geometry, one-hot
    np.testing.assert_allclose(f, [expected], rtol=1e-6)
    assert f.dtype == np.float32


def test_anchors_come_first_and_are_rs2gs_boxes() -> None:
    anchors = default_anchors()
    f = frame_features(Frame(1280, 720, [Detection("car", (0, 0, 10, 10))]), anchors)
    assert f.shape == (len(anchors) + 1, 15)
    np.testing.assert_allclose(f[0, :4], [540 / 1280, 620 / 720, 740 / 1280, 1.0], rtol=1e-6)
    assert f[0, 6] == 1.0  # ego_car one-hot
    assert [int(np.argmax(row[6:])) for row in f[1:4]] == [CATEGORIES.index("lane")] * 3
    np.testing.assert_allclose(f[1:4, 0], [0.0, 0.5, 1.0])


@pytest.mark.parametrize("category", ["truck", "", "Car"])
def test_unknown_category_is_rejected(category: str) -> None:
    with pytest.raises(FeatureError, match="unknown category"):
        frame_features(Frame(10, 10, [Detection(category, (0, 0, 1, 1))]), ())


def test_empty_frame_gives_anchor_rows_only() -> None:
    assert frame_features(Frame(10, 10, []), default_anchors()).shape == (4, 15)


def test_noise_protocol_perturbs_boxes_recomputes_size_and_keeps_one_hot() -> None:
    rng = np.random.default_rng(0)
    f = frame_features(Frame(100, 100, [Detection("car", (10, 20, 40, 60))] * 50), ())
    noisy = add_box_noise(f, 0.3, rng)
    assert not np.allclose(noisy[:, :4], f[:, :4])
    assert noisy[:, :4].min() >= 0.0 and noisy[:, :4].max() <= 1.0
    np.testing.assert_allclose(noisy[:, 4], noisy[:, 2] - noisy[:, 0], atol=1e-6)
    np.testing.assert_allclose(noisy[:, 5], noisy[:, 3] - noisy[:, 1], atol=1e-6)
    np.testing.assert_array_equal(noisy[:, 6:], f[:, 6:])


def test_noise_protocol_respects_mask_sigma_zero_and_seed() -> None:
    f = frame_features(Frame(100, 100, [Detection("car", (10, 20, 40, 60))] * 3), ())
    mask = np.array([True, False, True])
    a = add_box_noise(f, 0.1, np.random.default_rng(3), mask)
    b = add_box_noise(f, 0.1, np.random.default_rng(3), mask)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a[1], f[1])
    np.testing.assert_array_equal(add_box_noise(f, 0.0, np.random.default_rng(0)), f)
