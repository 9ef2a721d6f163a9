"""Pinhole projection, near-plane clipping and occlusion against hand-computed cases."""

from __future__ import annotations

import math

import numpy as np
import pytest

from curve_lab.sim.camera import Camera, box_corners, occluded_fraction

# 128x72 with a 90 degree field of view: f = 64 px, principal point (64, 36).
CAM = Camera(width=128, height=72, hfov_deg=90.0, height_m=1.5)


def _project(camera: Camera, point: tuple[float, float, float], ego=(0.0, 0.0, 0.0)) -> np.ndarray:
    pts = camera.to_camera(np.array([point], dtype=float), *(np.array(v) for v in ego))
    return camera.project(pts)[0]


def test_focal_from_fov() -> None:
    assert CAM.focal_px == pytest.approx(64.0)
    wide = Camera(1600, 900, hfov_deg=70.0)
    assert wide.focal_px == pytest.approx(800 / math.tan(math.radians(35)))


@pytest.mark.parametrize(
    ("point", "expected"),
    [
        ((10.0, 0.0, 0.0), (64.0, 36.0 + 64 * 1.5 / 10)),  # road 10 m ahead: below centre
        ((10.0, -2.0, 0.0), (64.0 + 64 * 2 / 10, 45.6)),  # 2 m to the right (y is left)
        ((10.0, 0.0, 1.5), (64.0, 36.0)),  # at camera height: on the horizon
        ((20.0, 3.0, 3.0), (64.0 - 64 * 3 / 20, 36.0 - 64 * 1.5 / 20)),
    ],
)
def test_pinhole_hand_cases(point, expected) -> None:
    np.testing.assert_allclose(_project(CAM, point), expected, atol=1e-9)


def test_ego_pose_and_mount_offset() -> None:
    cam = Camera(128, 72, hfov_deg=90.0, height_m=1.5, forward_m=1.0)
    # Ego at the origin facing +y: the camera sits at (0, 1); right is +x.
    ego = (0.0, 0.0, math.pi / 2)
    np.testing.assert_allclose(_project(cam, (0.0, 11.0, 0.0), ego), (64.0, 45.6), atol=1e-9)
    np.testing.assert_allclose(_project(cam, (2.0, 11.0, 0.0), ego), (76.8, 45.6), atol=1e-9)


def test_pitch_moves_the_horizon_up() -> None:
    cam = Camera(128, 72, hfov_deg=90.0, height_m=1.5, pitch_deg=math.degrees(math.atan(0.25)))
    # A point at camera height appears f * tan(pitch) = 16 px above the centre.
    np.testing.assert_allclose(_project(cam, (10.0, 0.0, 1.5)), (64.0, 20.0), atol=1e-9)
    # The optical axis meets the road at 1.5 / tan(pitch) = 6 m: that point is the centre.
    np.testing.assert_allclose(_project(cam, (6.0, 0.0, 0.0)), (64.0, 36.0), atol=1e-9)


def _box(camera: Camera, x: float, y: float, heading: float = 0.0):
    corners = box_corners(np.array(x), np.array(y), np.array(heading), 4.5, 1.8, 1.5)
    cam = camera.to_camera(corners, np.array(0.0), np.array(0.0), np.array(0.0))
    return camera.boxes(cam)


def test_car_box_extent() -> None:
    boxes, visible, depth = _box(CAM, 20.0, 0.0)
    near = 20.0 - 2.25  # the rear face is the nearest
    expected = (64 - 64 * 0.9 / near, 36.0, 64 + 64 * 0.9 / near, 36 + 64 * 1.5 / near)
    np.testing.assert_allclose(boxes, expected, atol=1e-9)
    assert bool(visible) and float(depth) == pytest.approx(near)


def test_near_plane_clipping_extends_to_image_edge() -> None:
    # A car in the right lane whose rear is behind the camera plane: the clipped polytope reaches
    # the near plane, far outside the image, so the box runs to the right and bottom edges.
    boxes, visible, _ = _box(CAM, 2.0, -3.5)
    x_left = 64 + 64 * (3.5 - 0.9) / (2.0 + 2.25)
    np.testing.assert_allclose(boxes, (x_left, 36.0, 128.0, 72.0), atol=1e-9)
    assert bool(visible)


@pytest.mark.parametrize(("x", "y"), [(-10.0, 0.0), (5.0, 40.0)])
def test_behind_or_outside_is_culled(x: float, y: float) -> None:
    _, visible, _ = _box(CAM, x, y)
    assert not bool(visible)


def test_occlusion_by_nearer_opaque_boxes() -> None:
    boxes = np.array([[[0, 0, 100, 100], [10, 10, 20, 20], [90, 0, 110, 10]]], dtype=float)
    visible = np.ones((1, 3), dtype=bool)
    depth = np.array([[5.0, 20.0, 20.0]])
    hidden = occluded_fraction(boxes, visible, depth, np.array([True, True, True]))
    np.testing.assert_allclose(hidden, [[0.0, 1.0, 0.5]])
    # Signs and lights do not occlude.
    hidden = occluded_fraction(boxes, visible, depth, np.array([False, True, True]))
    np.testing.assert_allclose(hidden, [[0.0, 0.0, 0.0]])
