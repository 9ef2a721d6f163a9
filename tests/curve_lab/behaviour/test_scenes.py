"""The scenario builder: deterministic, physically sensible, and independent of the generator."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from curve_core.features import CATEGORIES, Frame
from curve_lab.behaviour.camera import Camera
from curve_lab.behaviour.detector import RESOLUTIONS, DetectorNoise, render
from curve_lab.behaviour.scenes import (
    BENIGN,
    CAR,
    FAMILIES,
    RISKY,
    Agent,
    braking_lead,
    closing_lead,
    crossing_pedestrian,
    cut_in_left,
    cut_in_right,
    observe_agents,
    parked_cars,
    passing_vehicle,
    steady_traffic,
    stopped_traffic,
)

T = 10
EXACT = DetectorNoise(jitter_rel=0.0, jitter_frac=0.0, dropout=0.0)


def detections(frames: list[Frame]) -> list[list[tuple]]:
    return [[(d.category, d.bbox, d.track_id) for d in f.detections] for f in frames]


def track_boxes(scene_builder, seed: int = 0, **overrides: float) -> np.ndarray:
    """Normalised boxes ``(T, 4)`` of the scene's first agent, without detector noise."""
    scene = scene_builder(np.random.default_rng(seed), T, noise=EXACT, **overrides)
    return scene.tracks[0].boxes


def test_the_builder_never_imports_the_benchmark_generator() -> None:
    code = (
        "import sys\n"
        "import numpy as np\n"
        "import curve_lab.behaviour.suite, curve_lab.bench.behaviour\n"
        "from curve_lab.behaviour.detector import render\n"
        "from curve_lab.behaviour.scenes import FAMILIES\n"
        "[render(b(np.random.default_rng(0), 10)) for b in FAMILIES.values()]\n"
        "print(sorted(m for m in sys.modules if m.startswith('curve_lab.sim')))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


@pytest.mark.parametrize("name", list(FAMILIES))
def test_a_scene_is_a_pure_function_of_its_seed(name: str) -> None:
    build = FAMILIES[name]
    a = render(build(np.random.default_rng(5), T))
    b = render(build(np.random.default_rng(5), T))
    c = render(build(np.random.default_rng(6), T))
    assert detections(a) == detections(b)
    assert detections(a) != detections(c)


@pytest.mark.parametrize("name", list(FAMILIES))
def test_frames_hold_whole_pixel_boxes_inside_the_image(name: str) -> None:
    for seed in range(10):
        scene = FAMILIES[name](np.random.default_rng(seed), T)
        frames = render(scene)
        assert (scene.width, scene.height) in RESOLUTIONS
        assert len(frames) == T
        assert [f.frame_index for f in frames] == list(range(T))
        for f in frames:
            assert (f.width, f.height) == (scene.width, scene.height)
            for d in f.detections:
                xl, yt, xr, yb = d.bbox
                assert 0 <= xl < xr <= f.width and 0 <= yt < yb <= f.height
                assert all(float(v).is_integer() for v in d.bbox)
                assert d.category in CATEGORIES
        assert sum(len(f.detections) for f in frames) > 0


def test_risky_and_benign_families_are_labelled_as_such() -> None:
    for name, build in FAMILIES.items():
        scene = build(np.random.default_rng(0), T)
        assert scene.family == name
        assert scene.risky == (name in RISKY)
    assert set(RISKY).isdisjoint(BENIGN)


def test_the_same_normalised_scene_at_another_resolution() -> None:
    scene = closing_lead(np.random.default_rng(3), T)
    for (w1, h1), (w2, h2) in [((1280, 720), (1920, 1080)), ((320, 180), (1600, 900))]:
        a, b = render(scene, w1, h1), render(scene, w2, h2)
        for fa, fb in zip(a, b, strict=True):
            assert [d.track_id for d in fa.detections] == [d.track_id for d in fb.detections]
            for da, db in zip(fa.detections, fb.detections, strict=True):
                na = np.array(da.bbox) / [w1, h1, w1, h1]
                nb = np.array(db.bbox) / [w2, h2, w2, h2]
                # Each is its resolution's nearest whole pixel to the same normalised box.
                assert np.abs(na - nb).max() <= 0.5 / h1 + 0.5 / h2 + 1e-12


def test_nearer_objects_are_larger_and_lower_in_the_image() -> None:
    camera = Camera()
    distance = np.array([[5.0, 15.0, 45.0]])
    boxes, visible = camera.project(np.zeros((1, 3)), distance, np.array([CAR] * 3))
    assert visible.all()
    height = boxes[0, :, 3] - boxes[0, :, 1]
    assert height[0] > height[1] > height[2]
    assert boxes[0, 0, 3] > boxes[0, 1, 3] > boxes[0, 2, 3] > 0.5  # below the horizon
    centre = (boxes[0, :, 0] + boxes[0, :, 2]) / 2
    np.testing.assert_allclose(centre, 0.5)  # dead ahead is the image's centre column


def test_a_car_right_behind_the_ego_is_not_seen() -> None:
    camera = Camera()
    _, visible = camera.project(np.zeros((1, 2)), np.array([[-3.0, 0.5]]), np.array([CAR] * 2))
    assert not visible.any()


def test_a_closing_lead_grows_and_sinks_frame_by_frame() -> None:
    boxes = track_boxes(closing_lead)
    height, width = boxes[:, 3] - boxes[:, 1], boxes[:, 2] - boxes[:, 0]
    assert (np.diff(height) > 0).all() and (np.diff(width) > 0).all()
    assert (np.diff(boxes[:, 3]) > 0).all()
    assert height[-1] > 1.5 * height[0]


def test_a_braking_lead_grows_faster_at_the_end_of_the_window() -> None:
    height = np.diff(track_boxes(braking_lead, onset=0.2)[:, 3])
    assert (height >= 0).all()
    assert height[-3:].mean() > 2 * height[:3].mean()


@pytest.mark.parametrize(("builder", "sign"), [(cut_in_left, 1.0), (cut_in_right, -1.0)])
def test_a_cut_in_drifts_toward_the_image_centre(builder, sign: float) -> None:
    boxes = track_boxes(builder)
    centre = (boxes[:, 0] + boxes[:, 2]) / 2
    start, end = centre[0] - 0.5, centre[-1] - 0.5
    assert np.sign(start) == -sign  # it starts in the lane on its own side
    assert abs(end) < abs(start)
    assert boxes[-1, 3] > boxes[0, 3]  # and it is slower than the ego


def test_a_crossing_pedestrian_is_on_a_collision_course() -> None:
    def centre_and_height(contact_lateral: float) -> tuple[np.ndarray, np.ndarray]:
        scene = crossing_pedestrian(
            np.random.default_rng(1), T, noise=EXACT, side=1.0, contact_lateral=contact_lateral
        )
        assert scene.tracks[0].category == "ped"
        boxes = scene.tracks[0].boxes
        return (boxes[:, 0] + boxes[:, 2]) / 2, boxes[:, 3] - boxes[:, 1]

    # Walking into the ego's path, it keeps its bearing while it grows...
    centre, height = centre_and_height(0.0)
    assert np.ptp(centre) < 0.01 and height[-1] > 1.3 * height[0]
    # ...where one that will pass 3 m to the right drifts to the right.
    centre, _ = centre_and_height(3.0)
    assert (np.diff(centre) > 0).all() and np.ptp(centre) > 0.05


def test_steady_and_stopped_leads_keep_their_size() -> None:
    for builder in (steady_traffic, stopped_traffic):
        for seed in range(5):
            boxes = track_boxes(builder, seed)
            height = boxes[:, 3] - boxes[:, 1]
            assert np.ptp(height) < 0.05 * height.mean()


def test_a_passing_vehicle_keeps_its_lane_and_parked_cars_their_kerb() -> None:
    for seed in range(10):
        scene = passing_vehicle(np.random.default_rng(seed), T, noise=EXACT)
        car = scene.tracks[0]
        boxes = car.boxes[car.present]
        assert ((boxes[:, 2] < 0.5) | (boxes[:, 0] > 0.5)).all()  # never across the centre
        parked = parked_cars(np.random.default_rng(seed), T, noise=EXACT)
        for track in parked.tracks:
            shown = track.boxes[track.present]
            right = shown[:, 0] > 0.5
            assert right.all() or (shown[:, 2] < 0.5).all()  # kerb (right) or a bystander


def test_an_override_changes_only_its_parameter() -> None:
    slow = closing_lead(np.random.default_rng(2), T, closing_speed=5.0, end_gap=6.0)
    fast = closing_lead(np.random.default_rng(2), T, closing_speed=9.0, end_gap=6.0)
    assert len(slow.tracks) == len(fast.tracks) > 0
    assert (slow.width, slow.height) == (fast.width, fast.height)
    first_slow, first_fast = slow.tracks[0].boxes, fast.tracks[0].boxes
    assert not np.allclose(first_slow[0], first_fast[0])  # farther at the start
    for a, b in zip(slow.tracks[1:], fast.tracks[1:], strict=True):
        np.testing.assert_array_equal(a.boxes, b.boxes)  # the bystanders are the same


def test_an_unknown_override_is_refused() -> None:
    with pytest.raises(ValueError, match="unknown scene parameters"):
        closing_lead(np.random.default_rng(0), T, closing_sped=5.0)


def test_the_detector_misses_at_its_dropout_rate() -> None:
    lateral, gap = np.zeros((T,)), np.full((T,), 20.0)
    agents = [Agent("car", lateral + k * 3.5, gap) for k in (-1, 0, 1)]
    for dropout in (0.0, 0.3):
        present = np.concatenate(
            [
                [
                    t.present
                    for t in observe_agents(
                        agents, np.random.default_rng(s), DetectorNoise(dropout=dropout), Camera()
                    )
                ]
                for s in range(200)
            ]
        )
        assert present.mean() == pytest.approx(1 - dropout, abs=0.03)


def test_jitter_moves_boxes_by_about_its_size() -> None:
    agents = [Agent("car", np.zeros(T), np.full(T, 10.0))]
    exact = observe_agents(agents, np.random.default_rng(0), EXACT, Camera())[0].boxes
    noise = DetectorNoise(jitter_rel=0.02, jitter_frac=0.0, dropout=0.0)
    noisy = observe_agents(agents, np.random.default_rng(0), noise, Camera())[0].boxes
    height = exact[:, 3] - exact[:, 1]
    error = (noisy - exact)[:, [1, 3]] / height[:, None]
    assert 0.01 < error.std() < 0.03


def test_a_car_hidden_behind_a_nearer_one_is_not_detected() -> None:
    agents = [
        Agent("car", np.zeros(T), np.full(T, 8.0)),
        Agent("car", np.zeros(T), np.full(T, 16.0)),
    ]
    near, far = observe_agents(agents, np.random.default_rng(0), EXACT, Camera())
    assert near.present.all() and not far.present.any()
