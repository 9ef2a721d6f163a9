"""Distribution drift of a scalar model output (the predictive uncertainty) against a reference.

A *reference summary* is a small, JSON-friendly description of a sample, written once (at
training time, into the checkpoint's ``reference`` key) and compared later with a window of
recent values seen in production:

- :func:`summarise` -- ``n``, ``mean``, 101 quantiles (0 %, 1 %, ..., 100 %), equal-frequency
  ``bin_edges`` taken from those quantiles and the reference's ``fractions`` per bin;
- :func:`psi` -- the population stability index over the reference's bins;
- :func:`ks_distance` -- the Kolmogorov-Smirnov distance to the reference CDF, interpolated
  linearly between its quantiles;
- :func:`rebin` -- the reference with another number of equal-frequency bins, from its
  quantiles;
- :func:`drift_test` -- the decision: PSI and KS against critical values for the *effective*
  sample size (:class:`DriftRule`), since consecutive predictions of one session are not
  independent;
- :func:`mean_test` -- the shift of a window's mean against the reference's
  (:class:`MeanRule`), the service's test of the collision-probability stream.

Pure numpy; :class:`DriftWindow` and :class:`MeanWindow` hold the recent values, the service
adds the gauges.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from statistics import NormalDist
from typing import Any

import numpy as np

NUM_QUANTILES = 101  # 0 %, 1 %, ..., 100 %
SIGNALS = ("shift", "uncertainty")  # what the distribution test watches, in order of preference
PSI_EPS = 1e-4  # floor of a bin fraction in PSI, so an empty bin costs a finite amount


def _as_values(values: Sequence[float] | np.ndarray) -> np.ndarray:
    arr = np.asarray(values, dtype=np.float64).reshape(-1)
    if arr.size == 0:
        raise ValueError("need at least one value")
    if not np.all(np.isfinite(arr)):
        raise ValueError("values must be finite")
    return arr


def watched_signal(reference: dict[str, Any]) -> str:
    """The output a checkpoint's ``reference`` block has the drift test watch: the shift score
    where the checkpoint has one (it moves when the input leaves the training distribution),
    else the aleatoric uncertainty."""
    return next((name for name in SIGNALS if name in reference), SIGNALS[-1])


def bin_index(edges: Sequence[float] | np.ndarray, values: np.ndarray) -> np.ndarray:
    """Bin of each value for bins ``(-inf, e_1), [e_1, e_2), ..., [e_{K-1}, inf)``.

    The outer edges ``e_0`` and ``e_K`` (the reference's minimum and maximum) are open, so a
    value outside the reference's range still lands in the first or last bin.

    Shapes: ``edges (K + 1,)``, ``values (M,)`` -> ``(M,)`` int in ``[0, K)``.
    """
    inner = np.asarray(edges, dtype=np.float64)[1:-1]
    return np.searchsorted(inner, values, side="right")


def bin_fractions(edges: Sequence[float] | np.ndarray, values: np.ndarray) -> np.ndarray:
    """Fraction of ``values`` in each of the ``len(edges) - 1`` bins of :func:`bin_index`."""
    k = len(edges) - 1
    counts = np.bincount(bin_index(edges, values), minlength=k)
    return counts / len(values)


def summarise(values: Sequence[float] | np.ndarray, num_bins: int = 20) -> dict[str, Any]:
    """A JSON-friendly reference summary of a sample.

    Args:
        values (Sequence[float]): finite sample, at least one value.
        num_bins (int, optional): equal-frequency bins for :func:`psi` (default: 20).

    Returns:
        ``{"n", "mean", "std", "quantiles", "bin_edges", "fractions"}``: ``quantiles`` has 101
        values (the 0 %, 1 %, ..., 100 % quantiles, numpy's linear interpolation); ``bin_edges``
        are the ``num_bins + 1`` quantiles at ``0, 100 / num_bins, ..., 100`` % interpolated from
        ``quantiles``, with repeated edges (ties in the sample) dropped, so there may be fewer
        bins; ``fractions`` are the sample's fractions per bin (they sum to 1).
    """
    if num_bins < 1:
        raise ValueError(f"num_bins must be >= 1, got {num_bins}")
    arr = _as_values(values)
    quantiles = np.quantile(arr, np.linspace(0.0, 1.0, NUM_QUANTILES))
    percent = np.linspace(0.0, 100.0, num_bins + 1)
    edges = np.unique(np.interp(percent, np.arange(NUM_QUANTILES), quantiles))
    if len(edges) == 1:  # a constant sample: one bin holding everything
        edges = np.array([edges[0], edges[0]])
    return {
        "n": int(arr.size),
        "mean": float(arr.mean()),
        "std": float(arr.std()),
        "quantiles": [float(q) for q in quantiles],
        "bin_edges": [float(e) for e in edges],
        "fractions": [float(f) for f in bin_fractions(edges, arr)],
    }


def psi(
    reference_summary: dict[str, Any], values: Sequence[float] | np.ndarray, eps: float = PSI_EPS
) -> float:
    """Population stability index of ``values`` against the reference's bins.

    .. math::
        \\mathrm{PSI} = \\sum_k (q_k - p_k) \\ln \\frac{q_k}{p_k}

    where :math:`p_k` are the reference's ``fractions``, :math:`q_k` the fractions of
    ``values`` in the same bins (:func:`bin_index`), both floored at ``eps`` (default:
    ``1e-4``). 0 for identical distributions; about 0.1 is commonly read as a moderate shift
    and 0.25 as a large one.
    """
    arr = _as_values(values)
    p = np.maximum(np.asarray(reference_summary["fractions"], dtype=np.float64), eps)
    q = np.maximum(bin_fractions(reference_summary["bin_edges"], arr), eps)
    return float(np.sum((q - p) * np.log(q / p)))


def _reference_cdf(quantiles: np.ndarray, x: np.ndarray, side: str) -> np.ndarray:
    """The reference CDF, linear between quantiles; ``side`` picks the right or left limit.

    Repeated quantiles (an atom in the reference) make the CDF jump there; the right limit
    takes the highest and the left limit the lowest probability of the tied quantiles.
    """
    m = len(quantiles)
    p = np.linspace(0.0, 1.0, m)
    if side == "right":
        idx = np.searchsorted(quantiles, x, side="right") - 1  # last k with q_k <= x
    else:
        idx = np.searchsorted(quantiles, x, side="left") - 1  # last k with q_k < x
    inside = (idx >= 0) & (idx < m - 1)
    i = np.clip(idx, 0, m - 2)
    lo, hi = quantiles[i], quantiles[i + 1]
    span = np.where(hi > lo, hi - lo, 1.0)
    interior = p[i] + (p[i + 1] - p[i]) * (x - lo) / span
    return np.where(inside, interior, np.where(idx < 0, 0.0, 1.0))


def ks_distance(reference_summary: dict[str, Any], values: Sequence[float] | np.ndarray) -> float:
    """Kolmogorov-Smirnov distance of the sample's empirical CDF to the reference CDF.

    .. math::
        D = \\sup_x |F_n(x) - F_{ref}(x)|

    where :math:`F_n` is the empirical CDF of ``values`` and :math:`F_{ref}` interpolates the
    reference's 101 quantiles linearly (0 below the minimum, 1 above the maximum). Between
    consecutive points of the union of sample values and reference quantiles :math:`F_n` is
    constant and :math:`F_{ref}` linear, so the supremum is attained at one of those points,
    as a left or right limit: this is exact, not a grid approximation.
    """
    arr = np.sort(_as_values(values))
    quantiles = np.asarray(reference_summary["quantiles"], dtype=np.float64)
    points = np.union1d(arr, quantiles)
    n = len(arr)
    emp_right = np.searchsorted(arr, points, side="right") / n
    emp_left = np.searchsorted(arr, points, side="left") / n
    right = np.abs(emp_right - _reference_cdf(quantiles, points, "right"))
    left = np.abs(emp_left - _reference_cdf(quantiles, points, "left"))
    return float(max(right.max(), left.max()))


def rebin(reference_summary: dict[str, Any], num_bins: int) -> dict[str, Any]:
    """The summary with ``num_bins`` equal-frequency bins taken from its 101 quantiles.

    ``bin_edges`` are the quantiles at ``0, 100 / num_bins, ..., 100`` % (interpolated, repeated
    edges dropped, as :func:`summarise` does); ``fractions`` are the reference CDF of
    :func:`ks_distance` over the bins of :func:`bin_index` (left limits at the inner edges, the
    outer bins open), so they sum to 1 and need no access to the reference sample.
    """
    if num_bins < 1:
        raise ValueError(f"num_bins must be >= 1, got {num_bins}")
    quantiles = np.asarray(reference_summary["quantiles"], dtype=np.float64)
    percent = np.linspace(0.0, 100.0, num_bins + 1)
    edges = np.unique(np.interp(percent, np.linspace(0.0, 100.0, len(quantiles)), quantiles))
    if len(edges) == 1:
        edges = np.array([edges[0], edges[0]])
    below = _reference_cdf(quantiles, edges[1:-1], "left")  # P(X < e_k), k = 1..K-1
    fractions = np.diff(np.concatenate([[0.0], below, [1.0]]))
    return {
        **reference_summary,
        "bin_edges": [float(e) for e in edges],
        "fractions": [float(f) for f in fractions],
    }


def chi2_quantile(p: float, dof: int) -> float:
    """The ``p`` quantile of chi-square with ``dof`` degrees of freedom (Wilson-Hilferty).

    .. math::
        \\chi^2_{k, p} \\approx k \\left(1 - \\frac{2}{9k} + z_p \\sqrt{\\frac{2}{9k}}\\right)^3

    where :math:`z_p` is the standard normal quantile; within 2 % of the exact value for
    ``dof >= 3`` and ``p`` up to 0.9999, and above it (28.06 for ``k = 9``, ``p = 0.999``,
    exact 27.88), so a critical value errs towards fewer alarms.
    """
    if dof < 1 or not 0.0 < p < 1.0:
        raise ValueError(f"need dof >= 1 and 0 < p < 1, got dof={dof}, p={p}")
    h = 2.0 / (9.0 * dof)
    return dof * max(1.0 - h + NormalDist().inv_cdf(p) * math.sqrt(h), 0.0) ** 3


@dataclass(frozen=True)
class DriftRule:
    """When a window of recent values has drifted from the reference.

    A window of ``n`` predictions is worth ``n_eff = n / frames_per_sample`` independent values
    (the reference ``m_eff = reference n / frames_per_sample``): a session posts consecutive
    frames whose windows share up to ``T - 1`` frames. Drift is flagged when a statistic is
    both *significant* at level ``alpha`` for that effective size and *material*:

    .. math::
        \\mathrm{PSI} > \\max\\left(\\psi_0, \\chi^2_{K-1, 1-\\alpha}
            \\left(\\tfrac{1}{n_{eff}} + \\tfrac{1}{m_{eff}}\\right)\\right)
        \\quad\\text{or}\\quad
        D > \\max\\left(D_0, c_\\alpha \\sqrt{\\tfrac{1}{n_{eff}} + \\tfrac{1}{m_{eff}}}\\right)

    where :math:`K` is ``num_bins`` (PSI is, to second order, Pearson's chi-square over
    :math:`n_{eff}`), :math:`c_\\alpha = \\sqrt{-\\ln(\\alpha / 2) / 2}` the asymptotic two-sample
    Kolmogorov-Smirnov constant, :math:`\\psi_0` ``psi_threshold`` and :math:`D_0`
    ``ks_threshold`` the smallest shifts worth an alarm.

    The defaults (``service/settings.py`` holds the service's) keep the false alarms on
    replayed in-distribution traffic at none while a shifted domain is flagged within a few
    hundred predictions; ``docs/drift.md`` records the calibration that chose them. ``num_bins``
    10 keeps two effective values per bin at 200 predictions, the chi-square approximation's
    floor.

    Args:
        num_bins (int, optional): equal-frequency PSI bins, :func:`rebin` (default: 10).
        frames_per_sample (float, optional): predictions worth one independent value
            (default: 10.0).
        alpha (float, optional): false-alarm level of one evaluation (default: 1e-3).
        psi_threshold (float, optional): smallest PSI flagged (default: 0.25).
        ks_threshold (float, optional): smallest KS distance flagged (default: 0.2).
    """

    num_bins: int = 10
    frames_per_sample: float = 10.0
    alpha: float = 1e-3
    psi_threshold: float = 0.25
    ks_threshold: float = 0.2

    def __post_init__(self) -> None:
        if self.num_bins < 2:
            raise ValueError(f"num_bins must be >= 2, got {self.num_bins}")
        if self.frames_per_sample < 1.0:
            raise ValueError(f"frames_per_sample must be >= 1, got {self.frames_per_sample}")
        if not 0.0 < self.alpha < 1.0:
            raise ValueError(f"alpha must be in (0, 1), got {self.alpha}")

    @classmethod
    def for_reference(
        cls, reference_summary: dict[str, Any], frames_per_sample: float | None = None, **rule: Any
    ) -> DriftRule:
        """The rule with ``frames_per_sample`` if given, else the reference's measured one
        (``reference_summary["frames_per_sample"]``, :mod:`curve_lab.reference`), else the
        default; ``rule`` sets the other fields."""
        if frames_per_sample is None:
            frames_per_sample = reference_summary.get("frames_per_sample")
        if frames_per_sample is None:
            frames_per_sample = cls.frames_per_sample
        return cls(frames_per_sample=max(float(frames_per_sample), 1.0), **rule)

    def effective(self, n: int) -> float:
        """Independent values ``n`` predictions are worth (at least 1)."""
        return max(n / self.frames_per_sample, 1.0)

    def psi_critical(self, n: int, reference_n: int, bins: int) -> float:
        """PSI above which ``n`` values differ from ``reference_n`` at level ``alpha``."""
        scale = 1.0 / self.effective(n) + 1.0 / self.effective(reference_n)
        return chi2_quantile(1.0 - self.alpha, max(bins - 1, 1)) * scale

    def ks_critical(self, n: int, reference_n: int) -> float:
        """KS distance above which ``n`` values differ from ``reference_n`` at level ``alpha``."""
        scale = 1.0 / self.effective(n) + 1.0 / self.effective(reference_n)
        return math.sqrt(-math.log(self.alpha / 2.0) / 2.0) * math.sqrt(scale)


@dataclass(frozen=True)
class DriftTest:
    """One evaluation of :func:`drift_test`: the statistics and what they were held against."""

    n: int
    psi: float
    ks: float
    psi_limit: float  # max(psi_threshold, critical PSI)
    ks_limit: float  # max(ks_threshold, critical KS)

    @property
    def detected(self) -> bool:
        return self.psi > self.psi_limit or self.ks > self.ks_limit


def drift_test(
    reference_summary: dict[str, Any], values: Sequence[float] | np.ndarray, rule: DriftRule
) -> DriftTest:
    """PSI and KS distance of ``values`` against the reference, decided by ``rule``.

    ``reference_summary`` is used as given (its bins included): pass it through
    :func:`rebin` with ``rule.num_bins`` once, not per call.
    """
    arr = _as_values(values)
    bins, ref_n = len(reference_summary["fractions"]), int(reference_summary["n"])
    return DriftTest(
        n=len(arr),
        psi=psi(reference_summary, arr),
        ks=ks_distance(reference_summary, arr),
        psi_limit=max(rule.psi_threshold, rule.psi_critical(len(arr), ref_n, bins)),
        ks_limit=max(rule.ks_threshold, rule.ks_critical(len(arr), ref_n)),
    )


def reference_std(reference_summary: dict[str, Any]) -> float:
    """The reference's standard deviation: its ``std``, else that of the distribution
    :func:`ks_distance` reads (uniform between consecutive quantiles), for summaries written
    before ``std`` was kept."""
    if "std" in reference_summary:
        return float(reference_summary["std"])
    q = np.asarray(reference_summary["quantiles"], dtype=np.float64)
    lo, hi = q[:-1], q[1:]  # each segment holds 1 / (len(q) - 1) of the mass, uniformly
    mean = float(np.mean((lo + hi) / 2.0))
    second = float(np.mean((lo * lo + lo * hi + hi * hi) / 3.0))
    return math.sqrt(max(second - mean * mean, 0.0))


@dataclass(frozen=True)
class MeanRule:
    """When a window's mean has moved from the reference's: a two-sided z-test for the
    effective sample size, and a materiality threshold.

    .. math::
        |\\bar x - \\mu| > \\max\\left(\\delta_0, z_{1-\\alpha/2}\\, \\sigma
            \\sqrt{\\tfrac{1}{n_{eff}} + \\tfrac{1}{m_{eff}}}\\right)

    where :math:`\\mu, \\sigma` are the reference's mean and standard deviation
    (:func:`reference_std`), :math:`n_{eff}, m_{eff}` as in :class:`DriftRule` and
    :math:`\\delta_0` ``threshold``. The service applies it to the collision probability,
    whose mean is the predicted positive rate: a change of the traffic's conflict rate moves
    it first (the ``shifted`` preset: about 44 % positive against 15 % in ``source``), where
    KS and PSI of the whole distribution, spread over its shape, need more sessions.

    Args:
        frames_per_sample (float, optional): predictions worth one independent value
            (default: 10.0).
        alpha (float, optional): false-alarm level of one evaluation (default: 5e-4).
        threshold (float, optional): smallest shift of the mean flagged (default: 0.05).
    """

    frames_per_sample: float = 10.0
    alpha: float = 5e-4
    threshold: float = 0.05

    def __post_init__(self) -> None:
        if self.frames_per_sample < 1.0:
            raise ValueError(f"frames_per_sample must be >= 1, got {self.frames_per_sample}")
        if not 0.0 < self.alpha < 1.0:
            raise ValueError(f"alpha must be in (0, 1), got {self.alpha}")
        if self.threshold < 0.0:
            raise ValueError(f"threshold must be >= 0, got {self.threshold}")

    def effective(self, n: int) -> float:
        """Independent values ``n`` predictions are worth (at least 1)."""
        return max(n / self.frames_per_sample, 1.0)

    def critical(self, n: int, reference_n: int, std: float) -> float:
        """Shift of the mean above which ``n`` values differ from ``reference_n`` at ``alpha``."""
        scale = 1.0 / self.effective(n) + 1.0 / self.effective(reference_n)
        return NormalDist().inv_cdf(1.0 - self.alpha / 2.0) * std * math.sqrt(scale)


@dataclass(frozen=True)
class MeanTest:
    """One evaluation of :func:`mean_test`."""

    n: int
    mean: float
    shift: float  # mean - reference mean
    limit: float  # max(threshold, critical shift)

    @property
    def detected(self) -> bool:
        return abs(self.shift) > self.limit


def mean_test(
    reference_summary: dict[str, Any], values: Sequence[float] | np.ndarray, rule: MeanRule
) -> MeanTest:
    """The shift of ``values``' mean from the reference's, decided by ``rule``."""
    arr = _as_values(values)
    mean = float(arr.mean())
    critical = rule.critical(
        len(arr), int(reference_summary["n"]), reference_std(reference_summary)
    )
    return MeanTest(
        n=len(arr),
        mean=mean,
        shift=mean - float(reference_summary["mean"]),
        limit=max(rule.threshold, critical),
    )


@dataclass(frozen=True)
class DriftPolicy:
    """How the two drift tests combine, for the service and for the tools that check it.

    The distribution test (PSI and KS, :class:`DriftRule`) watches ``signal``
    (:func:`watched_signal`); the mean test (:class:`MeanRule`) watches the collision
    probability when the reference has its summary and ``mean_threshold`` is not ``None``.
    Bonferroni: ``alpha`` is split evenly over the tests that run, so the pair's false-alarm
    level per evaluation stays ``alpha``. A test's ``frames_per_sample`` is the given value,
    else its own reference's measured one, else (the distribution test) :class:`DriftRule`'s
    default or (the mean test) the distribution test's.
    """

    signal: str
    distribution: DriftRule
    mean: MeanRule | None

    @classmethod
    def for_reference(
        cls,
        reference: dict[str, Any],
        *,
        frames_per_sample: float | None = None,
        alpha: float = DriftRule.alpha,
        mean_threshold: float | None = MeanRule.threshold,
        **rule: Any,
    ) -> DriftPolicy:
        """The policy for a checkpoint's whole ``reference`` block; ``rule`` sets the
        distribution test's other fields (bins, thresholds)."""
        signal = watched_signal(reference)
        probability = reference.get("collision_probability") if signal in reference else None
        if mean_threshold is None:
            probability = None
        tests = 1 + (probability is not None)
        distribution = DriftRule.for_reference(
            reference.get(signal) or {}, frames_per_sample, alpha=alpha / tests, **rule
        )
        mean = None
        if probability is not None and mean_threshold is not None:
            fps = frames_per_sample
            if fps is None:
                fps = probability.get("frames_per_sample", distribution.frames_per_sample)
            mean = MeanRule(max(float(fps), 1.0), alpha / tests, mean_threshold)
        return cls(signal, distribution, mean)


class _RecentValues:
    """The last ``window`` values; :meth:`recent` gives them once ``min_samples`` are in."""

    def __init__(self, *, window: int, min_samples: int) -> None:
        if window < 1:
            raise ValueError(f"window must be >= 1, got {window}")
        self.min_samples = max(1, min(min_samples, window))
        self.values: deque[float] = deque(maxlen=window)

    def __len__(self) -> int:
        return len(self.values)

    def append(self, value: float) -> None:
        self.values.append(float(value))

    def recent(self) -> np.ndarray | None:
        """The window ``(n,)`` as float64, or ``None`` while it holds fewer than min_samples."""
        if len(self.values) < self.min_samples:
            return None
        return np.fromiter(self.values, dtype=np.float64, count=len(self.values))


class DriftWindow(_RecentValues):
    """The last ``window`` values and :func:`drift_test` on them against one reference.

    Args:
        reference_summary (dict): :func:`summarise` of the reference (rebinned here to
            ``rule.num_bins``).
        rule (DriftRule): the decision.
        window (int): recent values kept.
        min_samples (int): values needed before :meth:`test` decides (at most ``window``).
    """

    def __init__(
        self, reference_summary: dict[str, Any], rule: DriftRule, *, window: int, min_samples: int
    ) -> None:
        super().__init__(window=window, min_samples=min_samples)
        self.reference = rebin(reference_summary, rule.num_bins)
        self.rule = rule

    def test(self) -> DriftTest | None:
        """The rule's verdict on the window; ``None`` while it holds fewer than ``min_samples``."""
        recent = self.recent()
        return None if recent is None else drift_test(self.reference, recent, self.rule)


class MeanWindow(_RecentValues):
    """The last ``window`` values and :func:`mean_test` on them (as :class:`DriftWindow`)."""

    def __init__(
        self, reference_summary: dict[str, Any], rule: MeanRule, *, window: int, min_samples: int
    ) -> None:
        super().__init__(window=window, min_samples=min_samples)
        self.reference = reference_summary
        self.rule = rule

    def test(self) -> MeanTest | None:
        """The rule's verdict on the window; ``None`` while it holds fewer than ``min_samples``."""
        recent = self.recent()
        return None if recent is None else mean_test(self.reference, recent, self.rule)


__all__ = [
    "DriftRule",
    "DriftTest",
    "DriftWindow",
    "MeanRule",
    "MeanTest",
    "MeanWindow",
    "bin_fractions",
    "bin_index",
    "chi2_quantile",
    "drift_test",
    "ks_distance",
    "mean_test",
    "psi",
    "rebin",
    "reference_std",
    "summarise",
]
