"""Distribution drift of a scalar model output (the predictive uncertainty) against a reference.

A *reference summary* is a small, JSON-friendly description of a sample, written once (at
training time, into the checkpoint's ``reference`` key) and compared later with a window of
recent values seen in production:

- :func:`summarise` -- ``n``, ``mean``, 101 quantiles (0 %, 1 %, ..., 100 %), equal-frequency
  ``bin_edges`` taken from those quantiles and the reference's ``fractions`` per bin;
- :func:`psi` -- the population stability index over the reference's bins;
- :func:`ks_distance` -- the Kolmogorov-Smirnov distance to the reference CDF, interpolated
  linearly between its quantiles.

Pure numpy, no state: the service keeps the sliding window and the gauges.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

NUM_QUANTILES = 101  # 0 %, 1 %, ..., 100 %
PSI_EPS = 1e-4  # floor of a bin fraction in PSI, so an empty bin costs a finite amount


def _as_values(values: Sequence[float] | np.ndarray) -> np.ndarray:
    arr = np.asarray(values, dtype=np.float64).reshape(-1)
    if arr.size == 0:
        raise ValueError("need at least one value")
    if not np.all(np.isfinite(arr)):
        raise ValueError("values must be finite")
    return arr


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
        ``{"n", "mean", "quantiles", "bin_edges", "fractions"}``: ``quantiles`` has 101 values
        (the 0 %, 1 %, ..., 100 % quantiles, numpy's linear interpolation); ``bin_edges`` are the
        ``num_bins + 1`` quantiles at ``0, 100 / num_bins, ..., 100`` % interpolated from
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


__all__ = ["bin_fractions", "bin_index", "ks_distance", "psi", "summarise"]
