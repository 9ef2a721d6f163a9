"""Episodes, sequences and windows: labels, determinism, frame validity, observation-only noise."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from curve_core.features import CATEGORIES, Frame
from curve_lab.sim import (
    Episode,
    LabelledSequence,
    SimConfig,
    generate_episodes,
    generate_sequences,
    get_preset,
    sample_windows,
)
from curve_lab.sim.collision import rect_corners
from tests.curve_lab.sim.sim_reference import reference_overlap


def _frames_key(frames: list[Frame]) -> list[tuple]:
    return [
        (
            f.width,
            f.height,
            f.frame_index,
            f.timestamp,
            [(d.category, d.bbox, d.track_id, d.score) for d in f.detections],
        )
        for f in frames
    ]


def _reference_contact(ep: Episode) -> np.ndarray:
    """Ego contact per step recomputed from the trajectory with the non-SAT polygon check."""
    tr = ep.trajectory
    assert tr is not None
    corners = rect_corners(tr.x, tr.y, tr.heading, tr.length, tr.width)  # (L, A, 4, 2)
    reach = 0.5 * np.hypot(tr.length, tr.width)
    out = np.zeros(tr.x.shape[0], dtype=bool)
    for k in range(tr.x.shape[0]):
        for j in range(1, tr.x.shape[1]):
            if np.hypot(tr.x[k, j] - tr.x[k, 0], tr.y[k, j] - tr.y[k, 0]) > reach[0] + reach[j]:
                continue  # circumscribed circles apart: certainly disjoint
            if reference_overlap(corners[k, 0], corners[k, j]):
                out[k] = True
                break
    return out


@pytest.fixture(scope="module")
def episodes() -> list[Episode]:
    """Accident-prone episodes (the shifted domain) long enough for several windows."""
    return generate_episodes(get_preset("shifted", seed=3), num_episodes=40, steps=40)


def test_episode_shapes(episodes: list[Episode]) -> None:
    for ep in episodes:
        assert len(ep.frames) == 40
        assert ep.contact.shape == (40,) and ep.contact.dtype == bool
        assert [f.frame_index for f in ep.frames] == list(range(40))
        assert ep.frames[7].timestamp == pytest.approx(0.7)
        assert ep.trajectory is not None and ep.trajectory.x.shape[0] == 40


def test_contact_agrees_with_independent_footprint_check(episodes: list[Episode]) -> None:
    contact = np.stack([ep.contact for ep in episodes])
    reference = np.stack([_reference_contact(ep) for ep in episodes])
    assert 5 <= contact.any(axis=1).sum() <= 35  # both kinds of episode are present
    np.testing.assert_array_equal(contact, reference)


def test_window_labels_follow_the_footprints(episodes: list[Episode]) -> None:
    windows = sample_windows(episodes, 10, 10, np.random.default_rng(1), min_len=1, per_episode=6)
    assert len(windows) == 6 * len(episodes)
    by_id = {ep.meta["episode_id"]: _reference_contact(ep) for ep in episodes}
    labels = []
    for w in windows:
        ref = by_id[w.meta["episode_id"]]
        start, end = w.meta["start"], w.meta["end"]
        assert w.label == int(ref[start : end + 11].any())
        labels.append(w.label)
    assert 0 < np.mean(labels) < 1


def test_partial_windows(episodes: list[Episode]) -> None:
    windows = sample_windows(episodes, 10, 10, np.random.default_rng(2), min_len=1, per_episode=8)
    lengths = {len(w.frames) for w in windows}
    assert min(lengths) >= 1 and max(lengths) == 10 and len(lengths) > 5
    for w in windows:
        idx = [f.frame_index for f in w.frames]
        assert idx == list(range(w.meta["start"], w.meta["end"] + 1))
        assert w.meta["end"] + 10 <= 39  # the horizon lies inside the episode
    full = sample_windows(episodes, 10, 10, np.random.default_rng(2), min_len=10)
    assert {len(w.frames) for w in full} == {10}


def test_sequences_are_windows_of_their_episodes() -> None:
    cfg = get_preset("source", seed=4, num_sequences=24, conflict_share=0.8)
    seqs = generate_sequences(cfg)
    eps = generate_episodes(cfg, steps=cfg.window + cfg.horizon_steps)
    assert len(seqs) == len(eps) == 24
    for seq, ep in zip(seqs, eps, strict=True):
        assert len(seq.frames) == cfg.window
        assert _frames_key(seq.frames) == _frames_key(ep.frames[: cfg.window])
        assert seq.label == int(_reference_contact(ep).any())
    assert 0 < np.mean([s.label for s in seqs]) < 1


def _key(seqs: list[LabelledSequence]) -> list[tuple]:
    return [(s.label, s.meta["cue"], _frames_key(s.frames)) for s in seqs]


def test_same_seed_same_data_different_seed_different() -> None:
    cfg = get_preset("real_like", seed=11, num_sequences=20)
    first, again = generate_sequences(cfg), generate_sequences(cfg)
    assert _key(first) == _key(again)
    other = generate_sequences(dataclasses.replace(cfg, seed=12))
    assert _key(first) != _key(other)


@pytest.mark.parametrize("preset", ["source", "shifted", "real_like"])
def test_frames_are_valid_detector_output(preset: str) -> None:
    cfg = get_preset(preset, seed=5, num_sequences=30)
    allowed = set(CATEGORIES) - {"ego_car", "lane"}
    count = 0
    for seq in generate_sequences(cfg):
        assert len(seq.frames) == cfg.window and seq.label in (0, 1)
        for k, frame in enumerate(seq.frames):
            assert (frame.width, frame.height) == (cfg.image_width, cfg.image_height)
            assert frame.frame_index == k and frame.timestamp == pytest.approx(0.1 * k)
            assert len(frame.detections) <= cfg.max_detections
            for det in frame.detections:
                count += 1
                assert det.category in allowed
                x_l, y_t, x_r, y_b = det.bbox
                assert 0 <= x_l <= x_r <= frame.width and 0 <= y_t <= y_b <= frame.height
                assert all(float(v).is_integer() for v in det.bbox)  # whole pixels
                assert x_r - x_l >= cfg.min_box_px and y_b - y_t >= cfg.min_box_px
                assert det.score is not None and 0 < det.score < 1
    assert count > 30 * cfg.window * 3


def test_environment_changes_only_the_observation() -> None:
    base = get_preset("real_like", seed=8, num_sequences=12)
    changed = dataclasses.replace(
        base,
        weather_mix={"hard_rain_night": 1.0},
        camera_hfov_deg=(60.0, 60.0),
        camera_height_m=(2.5, 2.5),
        image_width=320,
        image_height=180,
        cue_p_risky=0.0,
        cue_p_safe=1.0,
    )
    a, b = generate_episodes(base, steps=20), generate_episodes(changed, steps=20)
    for ea, eb in zip(a, b, strict=True):
        np.testing.assert_array_equal(ea.contact, eb.contact)
        np.testing.assert_array_equal(ea.trajectory.x, eb.trajectory.x)
        np.testing.assert_array_equal(ea.trajectory.y, eb.trajectory.y)
        assert eb.meta["weather"] == "hard_rain_night"
        assert eb.meta["cue"] == (not eb.contact.any())  # the reversed cue of `changed`
    assert _frames_key(a[0].frames) != _frames_key(b[0].frames)


def test_detections_are_capped() -> None:
    cfg = get_preset("shifted", seed=2, num_sequences=10, max_detections=5)
    for seq in generate_sequences(cfg):
        assert all(len(f.detections) <= 5 for f in seq.frames)


def test_preset_overrides_and_validation() -> None:
    cfg = get_preset("source", seed=3, num_sequences=7)
    assert (cfg.seed, cfg.num_sequences, cfg.image_width, cfg.image_height) == (3, 7, 128, 72)
    assert get_preset("shifted").image_width == 1600
    assert SimConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(KeyError):
        get_preset("carla")
    with pytest.raises(ValueError, match="unknown SimConfig fields"):
        get_preset("source", sead=1)
    with pytest.raises(ValueError, match="cue_p_risky"):
        get_preset("source", cue_p_risky=1.5)
    with pytest.raises(ValueError, match="weather_mix"):
        get_preset("source", weather_mix={"sandstorm": 1.0})
    with pytest.raises(ValueError, match="lo <= hi"):
        get_preset("source", camera_hfov_deg=(100.0, 60.0))


def test_sample_windows_rejects_bad_lengths(episodes: list[Episode]) -> None:
    with pytest.raises(ValueError):
        sample_windows(episodes, window=10, min_len=11)
