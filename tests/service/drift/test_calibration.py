"""Drift that does not cry wolf, on the real model's answers.

Traffic is what ``curve replay --preset P --seed S --index I`` posts for I = 0..49 (sequences
of T frames, one session each, posted frame by frame one session after another), answered by
the checkpoint as the service answers it (:func:`curve_lab.reference.replay_streams`), and
fed to the service's :class:`~service.drift.DriftMonitor` built from the default settings
(uncertainty PSI/KS and the collision probability's mean, ``alpha`` split between them). The
gauge ``curve_uncertainty_drift_detected`` is read after every prediction. The measurement
behind the defaults is ``python -m curve_lab.reference_calibration`` (1,000 predictions
per seed, 5 shifted seeds); this is its bounded form.

The checkpoint is ``weights/curve-v1`` unless ``DRIFT_TEST_CHECKPOINT`` names another; its
reference is used when it is a replayed one (``reference["replay"]``), else one is replayed
here from validation episodes (curve-v1's was taken on validation windows).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import pytest

from curve_core.model.curve import CurveModel
from curve_lab.reference import StreamOutputs
from curve_lab.reference_calibration import SHIFTED_SEED_OFFSET, checkpoint_reference, traffic
from service.drift import DriftMonitor
from service.metrics import ServiceMetrics
from service.settings import Settings

ROOT = Path(__file__).resolve().parents[3]
CHECKPOINT = Path(os.environ.get("DRIFT_TEST_CHECKPOINT", ROOT / "weights" / "curve-v1"))
SEEDS = range(20)  # independent in-distribution replays
SESSIONS = 50  # per seed: 500 predictions at T = 10, one full drift window
SHIFTED_SEEDS = range(SHIFTED_SEED_OFFSET, SHIFTED_SEED_OFFSET + 5)
REFERENCE_EPISODES = 200  # when the checkpoint's reference is not a replay
DETECT_WITHIN = 500

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def model_and_reference() -> tuple[CurveModel, dict[str, Any]]:
    return checkpoint_reference(CHECKPOINT, REFERENCE_EPISODES)


@pytest.fixture(scope="module")
def source_traffic(model_and_reference) -> list[StreamOutputs]:
    model, _ = model_and_reference
    return [traffic(model, "source", seed, SESSIONS) for seed in SEEDS]


@pytest.fixture(scope="module")
def shifted_traffic(model_and_reference) -> list[StreamOutputs]:
    model, _ = model_and_reference
    return [traffic(model, "shifted", seed, SESSIONS) for seed in SHIFTED_SEEDS]


def detected_after_each(
    reference: dict[str, Any], outputs: StreamOutputs, upto: int | None = None
) -> tuple[list[float], int]:
    """The gauge after every prediction, and the prediction the monitor first decided at."""
    metrics = ServiceMetrics()
    monitor = DriftMonitor.from_checkpoint(reference, metrics, Settings())
    assert monitor.probability_window is not None  # both tests run
    gauge, first_decision = [], 0
    pairs = list(zip(outputs.uncertainty, outputs.probability, strict=True))[:upto]
    for i, (uncertainty, probability) in enumerate(pairs, start=1):
        monitor.observe(float(uncertainty), float(probability))
        if monitor.last is not None and not first_decision:
            first_decision = i
        gauge.append(metrics.registry.get_sample_value("curve_uncertainty_drift_detected"))
    return gauge, first_decision


def test_in_distribution_replay_from_20_seeds_never_flags(
    model_and_reference, source_traffic
) -> None:
    _, reference = model_and_reference
    settings = Settings()
    for seed, values in zip(SEEDS, source_traffic, strict=True):
        assert len(values) >= settings.drift_window
        gauge, first_decision = detected_after_each(reference, values)
        assert first_decision == settings.drift_min_samples  # it did decide, from then on
        assert max(gauge) == 0.0, f"seed {seed}: false alarm at prediction {gauge.index(1.0) + 1}"


def test_shifted_preset_flags_within_500_predictions(model_and_reference, shifted_traffic) -> None:
    _, reference = model_and_reference
    for seed, values in zip(SHIFTED_SEEDS, shifted_traffic, strict=True):
        assert len(values) >= DETECT_WITHIN
        gauge, _ = detected_after_each(reference, values, DETECT_WITHIN)
        assert 1.0 in gauge, f"shifted seed {seed}: not flagged within {DETECT_WITHIN}"
