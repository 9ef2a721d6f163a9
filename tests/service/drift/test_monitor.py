"""The service's drift monitor: settings reach the rule, gauges follow the window's verdict."""

from __future__ import annotations

import logging

import numpy as np
import pydantic
import pytest

from curve_core.drift import DriftRule, summarise
from service.drift import DriftMonitor
from service.metrics import ServiceMetrics
from service.settings import Settings


def reference(**extra: float) -> dict:
    return {**summarise(np.random.default_rng(0).normal(size=5000)), **extra}


def gauges(metrics: ServiceMetrics) -> tuple[float | None, ...]:
    value = metrics.registry.get_sample_value
    return (
        value("curve_uncertainty_drift", {"statistic": "psi"}),
        value("curve_uncertainty_drift", {"statistic": "ks"}),
        value("curve_uncertainty_drift_detected"),
    )


def test_settings_reach_the_rule_and_the_bins() -> None:
    settings = Settings(
        drift_bins=5,
        drift_frames_per_sample=3.0,
        drift_alpha=0.01,
        drift_psi_threshold=0.3,
        drift_ks_threshold=0.1,
        drift_window=300,
        drift_min_samples=50,
    )
    monitor = DriftMonitor.from_settings(reference(), ServiceMetrics(), settings)
    assert monitor.rule == DriftRule(
        num_bins=5, frames_per_sample=3.0, alpha=0.01, psi_threshold=0.3, ks_threshold=0.1
    )
    assert monitor.window is not None
    assert len(monitor.window.reference["fractions"]) == 5
    assert monitor.window.min_samples == 50 and monitor.window.values.maxlen == 300


def test_unset_frames_per_sample_takes_the_references_measurement() -> None:
    measured = DriftMonitor.from_settings(
        reference(frames_per_sample=8.4), ServiceMetrics(), Settings()
    )
    assert measured.rule.frames_per_sample == 8.4
    fallback = DriftMonitor.from_settings(reference(), ServiceMetrics(), Settings())
    assert fallback.rule.frames_per_sample == DriftRule.frames_per_sample


@pytest.mark.parametrize(
    "bad", [{"drift_frames_per_sample": 0.5}, {"drift_alpha": 0.0}, {"drift_bins": 1}]
)
def test_settings_refuse_bad_drift_knobs(bad: dict) -> None:
    with pytest.raises(pydantic.ValidationError):
        Settings(**bad)


def test_without_a_reference_nothing_is_evaluated() -> None:
    metrics = ServiceMetrics()
    monitor = DriftMonitor.from_settings(None, metrics, Settings())
    for value in np.linspace(0, 100, 600):
        monitor.observe(float(value))
    monitor.refresh()
    assert monitor.last is None and not monitor.detected
    assert gauges(metrics) == (0.0, 0.0, 0.0)


def test_gauges_flag_a_shift_and_clear_when_it_passes(caplog: pytest.LogCaptureFixture) -> None:
    metrics = ServiceMetrics()
    monitor = DriftMonitor(
        reference(),
        metrics,
        window=200,
        min_samples=100,
        psi_threshold=0.25,
        ks_threshold=0.2,
        frames_per_sample=1.0,
        refresh_every=25,
    )
    rng = np.random.default_rng(1)
    for value in rng.normal(size=99):
        monitor.observe(float(value))
    assert monitor.last is None  # fewer than min_samples: not decided
    caplog.set_level(logging.WARNING, logger="service.drift")
    for value in rng.normal(loc=2.0, size=101):
        monitor.observe(float(value))
    psi, ks, detected = gauges(metrics)
    assert detected == 1.0 and monitor.detected
    assert (psi, ks) == (monitor.psi, monitor.ks) and ks > 0.2
    for value in rng.normal(size=200):  # the window slides back to in-distribution values
        monitor.observe(float(value))
    assert gauges(metrics)[2] == 0.0 and not monitor.detected
    messages = [r.getMessage() for r in caplog.records]
    assert any(m.startswith("output drift detected over") for m in messages)
    assert any(m.startswith("output drift cleared over") for m in messages)


def test_probability_mean_shift_flags_alone_and_splits_alpha() -> None:
    metrics = ServiceMetrics()
    probability = {**summarise(np.random.default_rng(2).uniform(0.0, 0.5, size=5000))}
    monitor = DriftMonitor.from_checkpoint(
        {"uncertainty": reference(frames_per_sample=1.0), "collision_probability": probability},
        metrics,
        Settings(drift_frames_per_sample=1.0, drift_window=200, drift_min_samples=100),
    )
    assert monitor.rule.alpha == monitor.mean_rule.alpha == Settings().drift_alpha / 2
    assert monitor.mean_rule.threshold == Settings().drift_mean_threshold
    rng = np.random.default_rng(3)
    for _ in range(200):  # uncertainty in distribution, probability 0.2 higher
        monitor.observe(float(rng.normal()), float(rng.uniform(0.2, 0.7)))
    value = metrics.registry.get_sample_value
    assert not monitor.last.detected and monitor.last_probability.detected
    assert monitor.detected and gauges(metrics)[2] == 1.0
    shift = value("curve_uncertainty_drift", {"statistic": "probability_mean_shift"})
    assert shift == pytest.approx(0.2, abs=0.05) and shift == monitor.probability_shift
    # Without a probability reference, uncertainty alone gets all of alpha.
    alone = DriftMonitor.from_checkpoint({"uncertainty": reference()}, ServiceMetrics(), Settings())
    assert alone.probability_window is None and alone.rule.alpha == Settings().drift_alpha
