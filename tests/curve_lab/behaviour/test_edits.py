"""The edits that must not move the risk change what they say and nothing else."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from curve_lab.behaviour.detector import Scene, render
from curve_lab.behaviour.edits import (
    add_clutter,
    is_clutter,
    move_clutter,
    remove_clutter,
    renumber_tracks,
    shuffle_detections,
    subpixel_jitter,
)
from curve_lab.behaviour.scenes import parked_cars

T = 10


@pytest.fixture
def scene() -> Scene:
    return parked_cars(np.random.default_rng(4), T)


def agents_of(scene: Scene) -> list:
    return [t for t in scene.tracks if not is_clutter(t)]


def same_tracks(a: list, b: list) -> bool:
    return len(a) == len(b) and all(
        x.track_id == y.track_id
        and np.array_equal(x.boxes, y.boxes)
        and np.array_equal(x.present, y.present)
        for x, y in zip(a, b, strict=True)
    )


def test_added_clutter_is_light_and_sign_objects_in_the_upper_image(scene: Scene) -> None:
    cluttered = add_clutter(scene, np.random.default_rng(0), 8)
    clutter = [t for t in cluttered.tracks if is_clutter(t)]
    assert len(clutter) == 8
    assert {t.category for t in clutter} <= {"light", "sign"}
    assert len({t.track_id for t in cluttered.tracks}) == len(cluttered.tracks)
    for t in clutter:
        assert t.present.all()  # persistent
        assert (t.boxes[:, 3] <= 0.6).all() and (t.boxes >= 0).all() and (t.boxes <= 1).all()
        assert (t.boxes[:, 2] > t.boxes[:, 0]).all()
    assert same_tracks(agents_of(cluttered), agents_of(scene))
    more = add_clutter(cluttered, np.random.default_rng(1), 2)
    assert len({t.track_id for t in more.tracks}) == len(more.tracks)


def test_flickering_clutter_comes_and_goes(scene: Scene) -> None:
    cluttered = add_clutter(scene, np.random.default_rng(0), 200, presence=0.5)
    present = np.stack([t.present for t in cluttered.tracks if is_clutter(t)])
    assert present.any(axis=1).all()
    # Half the frames, and one more where a draw left an object in none.
    assert present.mean() == pytest.approx(0.5 + 0.5 / T, abs=0.03)
    shown = Counter(d.category for f in render(cluttered) for d in f.detections)
    assert shown["light"] + shown["sign"] > 0


def test_removing_keeps_the_asked_number_and_every_agent(scene: Scene) -> None:
    cluttered = add_clutter(scene, np.random.default_rng(0), 6)
    for keep in (0, 2, 5):
        fewer = remove_clutter(cluttered, np.random.default_rng(keep), keep)
        assert sum(is_clutter(t) for t in fewer.tracks) == keep
        assert same_tracks(agents_of(fewer), agents_of(scene))


def test_moving_changes_only_where_the_clutter_is(scene: Scene) -> None:
    cluttered = add_clutter(scene, np.random.default_rng(0), 5)
    moved = move_clutter(cluttered, np.random.default_rng(1))
    assert same_tracks(agents_of(moved), agents_of(scene))
    before = [t for t in cluttered.tracks if is_clutter(t)]
    after = [t for t in moved.tracks if is_clutter(t)]
    for a, b in zip(before, after, strict=True):
        assert (a.category, a.track_id) == (b.category, b.track_id)
        np.testing.assert_array_equal(a.present, b.present)
        assert not np.allclose(a.boxes, b.boxes)
        np.testing.assert_allclose(a.boxes[:, 2:] - a.boxes[:, :2], b.boxes[:, 2:] - b.boxes[:, :2])


def test_shuffling_keeps_each_frames_detections(scene: Scene) -> None:
    frames = render(add_clutter(scene, np.random.default_rng(0), 4))
    shuffled = shuffle_detections(frames, np.random.default_rng(0))
    reordered = 0
    for a, b in zip(frames, shuffled, strict=True):
        assert sorted(a.detections, key=repr) == sorted(b.detections, key=repr)
        reordered += a.detections != b.detections
    assert reordered > 0


def test_renumbering_is_one_to_one_and_the_same_in_every_frame(scene: Scene) -> None:
    frames = render(scene)
    renumbered = renumber_tracks(frames, np.random.default_rng(0))
    mapping: dict[int, int] = {}
    for a, b in zip(frames, renumbered, strict=True):
        for da, db in zip(a.detections, b.detections, strict=True):
            assert (da.category, da.bbox) == (db.category, db.bbox)
            assert mapping.setdefault(da.track_id, db.track_id) == db.track_id
    assert len(set(mapping.values())) == len(mapping)
    assert any(k != v for k, v in mapping.items())


def test_subpixel_jitter_stays_within_half_a_pixel_and_the_image(scene: Scene) -> None:
    frames = render(scene)
    jittered = subpixel_jitter(frames, np.random.default_rng(0))
    moved = 0.0
    for a, b in zip(frames, jittered, strict=True):
        for da, db in zip(a.detections, b.detections, strict=True):
            shift = np.abs(np.subtract(da.bbox, db.bbox))
            assert shift.max() <= 0.5 + 1e-9
            moved = max(moved, float(shift.max()))
            xl, yt, xr, yb = db.bbox
            assert 0 <= xl <= xr <= b.width and 0 <= yt <= yb <= b.height
    assert moved > 0.25
