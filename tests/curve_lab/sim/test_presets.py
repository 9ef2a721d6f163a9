"""The three domains as documented in docs/benchmark.md: positive ratios, the spurious cue, density.

Each domain is generated once per module (1500 sequences, seed 0); the slower high-resolution and
varied-camera domains are marked ``slow``.
"""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest

from curve_lab.sim import LabelledSequence, generate_sequences, get_preset

N = 1500
TARGET_POSITIVE = {"source": 0.14, "shifted": 0.45, "real_like": 0.46}
PRESETS = [
    pytest.param("source"),
    pytest.param("shifted", marks=pytest.mark.slow),
    pytest.param("real_like", marks=pytest.mark.slow),
]


@cache
def _sequences(preset: str) -> tuple[LabelledSequence, ...]:
    return tuple(generate_sequences(get_preset(preset, seed=0, num_sequences=N)))


def _labels_and_cue(preset: str) -> tuple[np.ndarray, np.ndarray]:
    seqs = _sequences(preset)
    return np.array([s.label for s in seqs]), np.array([s.meta["cue"] for s in seqs])


@pytest.mark.parametrize("preset", PRESETS)
def test_positive_ratio_within_three_points(preset: str) -> None:
    labels, _ = _labels_and_cue(preset)
    assert abs(labels.mean() - TARGET_POSITIVE[preset]) <= 0.03


@pytest.mark.parametrize("preset", PRESETS)
def test_positives_come_from_conflicts_and_some_conflicts_resolve(preset: str) -> None:
    seqs = _sequences(preset)
    none = [s.label for s in seqs if s.meta["scenario"] == "none"]
    resolved = [s.label for s in seqs if s.meta["outcome"] in ("ego_reacts", "other_yields")]
    assert np.mean(none) < 0.01  # ordinary driving, close cars included, rarely ends in contact
    assert len(resolved) > 50 and np.mean(resolved) < 0.35  # most resolved conflicts stay safe


def test_source_cue_is_tied_to_the_label() -> None:
    labels, cue = _labels_and_cue("source")
    cfg = get_preset("source")
    assert abs(cue[labels == 1].mean() - cfg.cue_p_risky) < 0.06
    assert abs(cue[labels == 0].mean() - cfg.cue_p_safe) < 0.03


def test_source_cue_is_visible_as_light_sign_clutter() -> None:
    seqs = _sequences("source")

    def clutter_per_frame(with_cue: bool) -> float:
        counts = [
            sum(d.category in ("light", "sign") for d in f.detections)
            for s in seqs
            if s.meta["cue"] == with_cue
            for f in s.frames
        ]
        return float(np.mean(counts))

    assert clutter_per_frame(True) - clutter_per_frame(False) > 1.5


@pytest.mark.parametrize("preset", ["shifted", "real_like"])
@pytest.mark.slow
def test_cue_is_independent_of_the_label_off_source(preset: str) -> None:
    labels, cue = _labels_and_cue(preset)
    assert abs(cue[labels == 1].mean() - cue[labels == 0].mean()) < 0.08


@pytest.mark.slow
def test_reversed_cue_override() -> None:
    cfg = get_preset("shifted", seed=1, num_sequences=300, cue_p_risky=0.2, cue_p_safe=0.8)
    seqs = generate_sequences(cfg)
    labels = np.array([s.label for s in seqs])
    cue = np.array([s.meta["cue"] for s in seqs])
    assert cue[labels == 1].mean() < 0.35 and cue[labels == 0].mean() > 0.65


@pytest.mark.slow
def test_scenes_are_populated_and_shifted_is_denser() -> None:
    def per_frame(preset: str) -> float:
        return float(np.mean([len(f.detections) for s in _sequences(preset) for f in s.frames]))

    assert per_frame("source") >= 6.0
    assert per_frame("real_like") >= 6.0
    assert per_frame("shifted") > 1.5 * per_frame("source")
