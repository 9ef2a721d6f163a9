"""Drift of the service's answers: the recent shift scores (or, for a checkpoint without a shift
density, uncertainties) and collision probabilities against the checkpoint's reference."""

from __future__ import annotations

import logging
from typing import Any

from curve_core.drift import (
    DriftPolicy,
    DriftRule,
    DriftTest,
    DriftWindow,
    MeanRule,
    MeanTest,
    MeanWindow,
    watched_signal,
)
from service.metrics import ServiceMetrics
from service.settings import Settings

log = logging.getLogger(__name__)

PROBABILITY_STATISTIC = "probability_mean_shift"  # label of the probability's gauge


class DriftMonitor:
    """Keeps the last ``window`` answers and publishes their distance to the reference.

    Two tests, combined by :class:`curve_core.drift.DriftPolicy` (the calibration tool,
    ``curve_lab.reference_calibration``, uses the same): ``alpha`` is split between them
    (``alpha / 2`` each; all of it for the first when the reference has no
    ``collision_probability``):

    - the uncertainties' PSI and KS distance, :func:`curve_core.drift.drift_test`, gauges
      ``curve_uncertainty_drift{statistic="psi"}`` and ``{statistic="ks"}``;
    - the shift of the collision probabilities' mean, :func:`curve_core.drift.mean_test`,
      gauge ``curve_uncertainty_drift{statistic="probability_mean_shift"}`` (window mean minus
      reference mean, signed).

    ``curve_uncertainty_drift_detected`` is 1 while either test flags the window (a
    statistic above both its materiality threshold and its critical value for the window's
    effective size, :class:`curve_core.drift.DriftRule`, :class:`curve_core.drift.MeanRule`),
    once at least ``min_samples`` answers were seen: the service's input/output distribution
    drifted. Without a reference (an old checkpoint) the gauges stay at 0. The statistics are
    recomputed every ``refresh_every`` answers and at every ``/metrics`` scrape
    (:meth:`refresh`), not per prediction: over a 500-value window they cost about as much as
    a model step. The measurement behind the split and the defaults is in
    :class:`curve_core.drift.DriftRule`'s docstring.

    The first test watches the checkpoint's shift score, the output that moves when the input
    leaves the training distribution (``reference["shift"]``); a checkpoint without one is
    watched on its uncertainty (``reference["uncertainty"]``), as before. ``signal`` names it.

    Args:
        reference (dict, optional): :func:`curve_core.drift.summarise` of the watched signal on
            the reference (the checkpoint's ``reference["shift"]`` or ``["uncertainty"]``).
        metrics (ServiceMetrics): where the gauges live.
        window (int): recent answers kept (default in settings: 500).
        min_samples (int): answers needed before drift is evaluated.
        psi_threshold (float): smallest PSI flagged.
        ks_threshold (float): smallest KS distance flagged.
        num_bins (int, optional): PSI bins (default: ``DriftRule.num_bins``).
        frames_per_sample (float, optional): predictions worth one independent value (default:
            each reference's measured ``frames_per_sample``, else ``DriftRule``'s).
        alpha (float, optional): false-alarm level of one evaluation, over both tests
            (default: ``DriftRule.alpha``).
        refresh_every (int): answers between two recomputations (default: 25).
        probability_reference (dict, optional): the checkpoint's
            ``reference["collision_probability"]`` (``None``: the probability is not tested).
        mean_threshold (float, optional): smallest shift of the mean probability flagged
            (default: ``MeanRule.threshold``).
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
        num_bins: int = DriftRule.num_bins,
        frames_per_sample: float | None = None,
        alpha: float = DriftRule.alpha,
        refresh_every: int = 25,
        probability_reference: dict[str, Any] | None = None,
        mean_threshold: float = MeanRule.threshold,
        signal: str = "uncertainty",
    ) -> None:
        block: dict[str, Any] = {}
        if reference is not None:  # an old checkpoint without one: nothing is monitored
            block = {signal: reference}
            if probability_reference is not None:
                block["collision_probability"] = probability_reference
        policy = DriftPolicy.for_reference(
            block,
            frames_per_sample=frames_per_sample,
            alpha=alpha,
            mean_threshold=mean_threshold,
            num_bins=num_bins,
            psi_threshold=psi_threshold,
            ks_threshold=ks_threshold,
        )
        self.signal, self.rule, self.mean_rule = signal, policy.distribution, policy.mean
        self.metrics = metrics
        self.window = (
            None
            if reference is None
            else DriftWindow(reference, self.rule, window=window, min_samples=min_samples)
        )
        self.probability_window: MeanWindow | None = None
        if self.mean_rule is not None and probability_reference is not None:
            self.probability_window = MeanWindow(
                probability_reference, self.mean_rule, window=window, min_samples=min_samples
            )
            metrics.drift.labels(statistic=PROBABILITY_STATISTIC).set(0.0)
        self.refresh_every, self._unrefreshed = max(1, refresh_every), 0
        self.last: DriftTest | None = None
        self.last_probability: MeanTest | None = None
        if reference is None:
            log.warning("checkpoint has no %s reference; drift is not monitored", signal)

    @classmethod
    def from_settings(
        cls,
        reference: dict[str, Any] | None,
        metrics: ServiceMetrics,
        settings: Settings,
        probability_reference: dict[str, Any] | None = None,
        signal: str = "uncertainty",
    ) -> DriftMonitor:
        """A monitor with the ``CURVE_DRIFT_*`` settings."""
        return cls(
            reference,
            metrics,
            window=settings.drift_window,
            min_samples=settings.drift_min_samples,
            psi_threshold=settings.drift_psi_threshold,
            ks_threshold=settings.drift_ks_threshold,
            num_bins=settings.drift_bins,
            frames_per_sample=settings.drift_frames_per_sample,
            alpha=settings.drift_alpha,
            probability_reference=probability_reference,
            mean_threshold=settings.drift_mean_threshold,
            signal=signal,
        )

    @classmethod
    def from_checkpoint(
        cls, reference: dict[str, Any] | None, metrics: ServiceMetrics, settings: Settings
    ) -> DriftMonitor:
        """:meth:`from_settings` on a checkpoint's whole ``reference`` block: its ``shift``
        summary (else ``uncertainty``) and its ``collision_probability`` summary."""
        block = reference or {}
        signal = watched_signal(block)
        return cls.from_settings(
            block.get(signal), metrics, settings, block.get("collision_probability"), signal
        )

    @property
    def psi(self) -> float:
        return 0.0 if self.last is None else self.last.psi

    @property
    def ks(self) -> float:
        return 0.0 if self.last is None else self.last.ks

    @property
    def probability_shift(self) -> float:
        return 0.0 if self.last_probability is None else self.last_probability.shift

    @property
    def detected(self) -> bool:
        """Either test flags: the answers' distribution drifted."""
        uncertainty = self.last is not None and self.last.detected
        probability = self.last_probability is not None and self.last_probability.detected
        return uncertainty or probability

    def observe(
        self, uncertainty: float, probability: float | None = None, shift: float | None = None
    ) -> None:
        """Add one prediction's uncertainty, collision probability and shift score (the
        watched one of the first and the last goes to the first test; the gauges follow every
        ``refresh_every`` answers)."""
        if self.window is None:
            return
        value = shift if self.signal == "shift" else uncertainty
        if value is None:
            return
        self.window.append(value)
        if self.probability_window is not None and probability is not None:
            self.probability_window.append(probability)
        self._unrefreshed += 1
        if self._unrefreshed >= self.refresh_every:
            self.refresh()

    def refresh(self) -> None:
        """Recompute the statistics over the window, decide, and set the gauges."""
        self._unrefreshed = 0
        test = None if self.window is None else self.window.test()
        if test is None:
            return
        mean = None if self.probability_window is None else self.probability_window.test()
        was = self.detected
        self.last, self.last_probability = test, mean
        if self.detected != was:
            log.warning(
                "output drift %s over %d predictions (%s psi %.3f, limit %.3f; ks "
                "%.3f, limit %.3f; probability mean shift %s)",
                "detected" if self.detected else "cleared",
                test.n,
                self.signal,
                test.psi,
                test.psi_limit,
                test.ks,
                test.ks_limit,
                "untested" if mean is None else f"{mean.shift:+.3f}, limit {mean.limit:.3f}",
            )
        self.metrics.drift.labels(statistic="psi").set(test.psi)
        self.metrics.drift.labels(statistic="ks").set(test.ks)
        if mean is not None:
            self.metrics.drift.labels(statistic=PROBABILITY_STATISTIC).set(mean.shift)
        self.metrics.drift_detected.set(1.0 if self.detected else 0.0)
