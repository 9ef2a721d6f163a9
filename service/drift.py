"""Uncertainty drift: a sliding window of recent uncertainties against the checkpoint reference."""

from __future__ import annotations

import logging
from collections import deque
from typing import Any

import numpy as np

from curve_core.drift import ks_distance, psi
from service.metrics import ServiceMetrics

log = logging.getLogger(__name__)


class DriftMonitor:
    """Keeps the last ``window`` uncertainties and publishes PSI and KS distance as gauges.

    ``curve_uncertainty_drift_detected`` is 1 while PSI or KS is above its threshold, once at
    least ``min_samples`` values were seen; without a reference (an old checkpoint) the gauges
    stay at 0. The statistics are recomputed every ``refresh_every`` values and at every
    ``/metrics`` scrape (:meth:`refresh`), not per prediction: over a 500-value window they cost
    about as much as a model step.

    Args:
        reference (dict, optional): :func:`curve_core.drift.summarise` of the reference
            uncertainties (the checkpoint's ``reference["uncertainty"]``).
        metrics (ServiceMetrics): where the gauges live.
        window (int): recent values kept (default in settings: 500).
        min_samples (int): values needed before drift is evaluated.
        psi_threshold (float): PSI above which drift is flagged.
        ks_threshold (float): KS distance above which drift is flagged.
        refresh_every (int): values between two recomputations (default: 25).
    """

    def __init__(
        self,
        reference: dict[str, Any] | None,
        metrics: ServiceMetrics,
        *,
        window: int,
        min_samples: int,
        psi_threshold: float,
        ks_threshold: float,
        refresh_every: int = 25,
    ) -> None:
        self.reference, self.metrics = reference, metrics
        self.min_samples = min(min_samples, window)
        self.psi_threshold, self.ks_threshold = psi_threshold, ks_threshold
        self.values: deque[float] = deque(maxlen=window)
        self.refresh_every, self._unrefreshed = max(1, refresh_every), 0
        self.psi = self.ks = 0.0
        self.detected = False
        if reference is None:
            log.warning("checkpoint has no uncertainty reference; drift is not monitored")

    def observe(self, uncertainty: float) -> None:
        """Add one prediction's uncertainty (the gauges follow every ``refresh_every`` values)."""
        self.values.append(float(uncertainty))
        self._unrefreshed += 1
        if self._unrefreshed >= self.refresh_every:
            self.refresh()

    def refresh(self) -> None:
        """Recompute PSI and KS over the window and set the gauges."""
        self._unrefreshed = 0
        if self.reference is None or len(self.values) < self.min_samples:
            return
        recent = np.fromiter(self.values, dtype=np.float64, count=len(self.values))
        self.psi = psi(self.reference, recent)
        self.ks = ks_distance(self.reference, recent)
        detected = self.psi > self.psi_threshold or self.ks > self.ks_threshold
        if detected != self.detected:
            log.warning(
                "uncertainty drift %s (psi %.3f, ks %.3f)",
                "detected" if detected else "cleared",
                self.psi,
                self.ks,
            )
        self.detected = detected
        self.metrics.drift.labels(statistic="psi").set(self.psi)
        self.metrics.drift.labels(statistic="ks").set(self.ks)
        self.metrics.drift_detected.set(1.0 if detected else 0.0)
