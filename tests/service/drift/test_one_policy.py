"""The service's drift monitor and the calibration tool run one policy: same rules, same verdicts
on the same stream."""

from __future__ import annotations

import numpy as np
import pytest

from curve_core.drift import summarise
from curve_lab.reference import StreamOutputs
from curve_lab.reference_calibration import Calibration, Rules, detected, evaluations
from service.drift import DriftMonitor
from service.metrics import ServiceMetrics
from service.settings import Settings


def _reference(with_shift: bool) -> dict:
    rng = np.random.default_rng(0)
    block = {
        "uncertainty": summarise(rng.gamma(2.0, 0.2, 3000)) | {"frames_per_sample": 4.0},
        "collision_probability": summarise(rng.beta(1, 9, 3000)) | {"frames_per_sample": 6.0},
    }
    if with_shift:
        block["shift"] = summarise(rng.gamma(4.0, 0.25, 3000)) | {"frames_per_sample": 5.0}
    return block


@pytest.mark.parametrize("with_shift", [True, False], ids=["shift", "uncertainty"])
def test_same_rules_and_same_verdicts_on_the_same_stream(with_shift: bool) -> None:
    reference, settings = _reference(with_shift), Settings()
    monitor = DriftMonitor.from_checkpoint(reference, ServiceMetrics(), settings)
    rules = Rules.split(
        reference,
        settings.drift_frames_per_sample,
        alpha=settings.drift_alpha,
        mean_threshold=settings.drift_mean_threshold,
        num_bins=settings.drift_bins,
        psi_threshold=settings.drift_psi_threshold,
        ks_threshold=settings.drift_ks_threshold,
    )
    assert (rules.uncertainty, rules.mean) == (monitor.rule, monitor.mean_rule)
    rng = np.random.default_rng(1)
    n = 1500  # in distribution, then drifting away
    drift = np.linspace(1.0, 2.5, n)
    outputs = StreamOutputs(
        uncertainty=rng.gamma(2.0, 0.2, n) * drift,
        probability=rng.beta(1, 9, n),
        stream=np.arange(n) // 10,
        position=np.arange(n) % 10,
        shift=rng.gamma(4.0, 0.25, n) * drift if with_shift else None,
    )
    calibration = Calibration(
        window=settings.drift_window, min_samples=settings.drift_min_samples, refresh_every=25
    )
    tool = {i: detected(v) for i, v in evaluations(outputs, reference, rules, calibration)}
    service = {}
    shifts = outputs.shift if outputs.shift is not None else [None] * n
    streams = zip(outputs.uncertainty, outputs.probability, shifts, strict=True)
    for i, (u, p, z) in enumerate(streams, 1):
        monitor.observe(float(u), float(p), None if z is None else float(z))
        if i % 25 == 0 and monitor.last is not None:
            service[i] = monitor.detected
    assert service == tool
    assert not tool[min(tool)] and tool[max(tool)]  # quiet at first, alarmed at the end
