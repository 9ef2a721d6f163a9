"""The drift decision: rebinned references, critical values for an effective size, the window."""

from __future__ import annotations

import math

import numpy as np
import pytest

from curve_core.drift import (
    DriftRule,
    DriftWindow,
    MeanRule,
    MeanWindow,
    chi2_quantile,
    drift_test,
    mean_test,
    psi,
    rebin,
    reference_std,
    summarise,
)

# Exact chi-square quantiles (scipy.stats.chi2.ppf).
CHI2_EXACT = [(9, 0.999, 27.877), (9, 0.9999, 33.720), (4, 0.999, 18.467), (19, 0.999, 43.820)]


def normal_reference(n: int = 20_000, seed: int = 0) -> dict:
    return summarise(np.random.default_rng(seed).normal(size=n))


def test_rebin_uniform_quantiles_gives_equal_bins() -> None:
    ref = rebin(summarise(np.arange(101), num_bins=20), 4)
    assert ref["bin_edges"] == pytest.approx([0, 25, 50, 75, 100])
    assert ref["fractions"] == pytest.approx([0.25] * 4)
    assert ref["n"] == 101 and len(ref["quantiles"]) == 101  # the rest is kept


def test_rebin_fractions_match_the_sample_and_keep_extra_keys() -> None:
    values = np.random.default_rng(3).gamma(2.0, size=5000)
    ref = rebin({**summarise(values), "frames_per_sample": 7.0}, 10)
    assert len(ref["fractions"]) == 10
    assert sum(ref["fractions"]) == pytest.approx(1.0)
    assert ref["fractions"] == pytest.approx([0.1] * 10, abs=1e-3)
    assert psi(ref, values) < 1e-3
    assert ref["frames_per_sample"] == 7.0


def test_rebin_with_ties_drops_repeated_edges() -> None:
    ref = rebin(summarise([1, 1, 1, 1, 2]), 4)
    assert ref["bin_edges"] == [1.0, 2.0]
    assert ref["fractions"] == [1.0]


@pytest.mark.parametrize(("dof", "p", "exact"), CHI2_EXACT)
def test_chi2_quantile_is_close_and_not_below_exact(dof: int, p: float, exact: float) -> None:
    got = chi2_quantile(p, dof)
    assert exact <= got <= 1.02 * exact


def test_critical_values_scale_with_the_effective_size() -> None:
    rule = DriftRule(frames_per_sample=10.0, alpha=1e-3)
    assert rule.effective(500) == 50.0
    assert rule.effective(3) == 1.0  # never below one value
    c = math.sqrt(-math.log(5e-4) / 2)  # 1.949
    assert rule.ks_critical(500, 6000) == pytest.approx(c * math.sqrt(1 / 50 + 1 / 600))
    assert rule.psi_critical(500, 6000, 10) == pytest.approx(
        chi2_quantile(0.999, 9) * (1 / 50 + 1 / 600)
    )
    independent = DriftRule(frames_per_sample=1.0, alpha=1e-3)
    assert independent.ks_critical(500, 6000) < rule.ks_critical(500, 6000)


def test_for_reference_takes_the_measured_design_effect_unless_set() -> None:
    ref = {"frames_per_sample": 8.4}
    assert DriftRule.for_reference(ref).frames_per_sample == 8.4
    assert DriftRule.for_reference(ref, 2.0).frames_per_sample == 2.0
    assert DriftRule.for_reference({}).frames_per_sample == DriftRule.frames_per_sample
    assert DriftRule.for_reference({}, num_bins=5).num_bins == 5


@pytest.mark.parametrize(
    "bad", [{"num_bins": 1}, {"frames_per_sample": 0.5}, {"alpha": 0.0}, {"alpha": 1.0}]
)
def test_rule_rejects_bad_knobs(bad: dict) -> None:
    with pytest.raises(ValueError):
        DriftRule(**bad)


def test_a_shift_needs_both_significance_and_size() -> None:
    ref = rebin(normal_reference(), 10)
    rng = np.random.default_rng(1)
    shift = rng.normal(loc=0.6, size=200)  # KS about 0.23: material
    # 200 predictions of 20 sessions (10 frames each) are worth 20 values: not significant.
    correlated = drift_test(ref, shift, DriftRule(frames_per_sample=10.0))
    assert correlated.ks > 0.2 and correlated.ks_limit > correlated.ks
    assert not correlated.detected
    # The same values, independent: significant and material.
    assert drift_test(ref, shift, DriftRule(frames_per_sample=1.0)).detected
    # Significant (50,000 values) but below the materiality thresholds: not flagged.
    tiny = drift_test(ref, rng.normal(loc=0.1, size=50_000), DriftRule(frames_per_sample=1.0))
    assert tiny.ks > DriftRule(frames_per_sample=1.0).ks_critical(50_000, 20_000)
    assert tiny.ks < 0.2 and tiny.psi < 0.25 and not tiny.detected


def test_in_distribution_values_are_not_flagged() -> None:
    ref = rebin(normal_reference(), 10)
    rule = DriftRule(frames_per_sample=1.0)
    for seed in range(20):
        same = np.random.default_rng(100 + seed).normal(size=300)
        assert not drift_test(ref, same, rule).detected, seed


def test_window_decides_only_after_min_samples_and_keeps_the_last_values() -> None:
    window = DriftWindow(normal_reference(), DriftRule(), window=50, min_samples=20)
    assert window.reference["fractions"] == pytest.approx([0.1] * 10, abs=2e-3)  # rebinned
    for v in range(19):
        window.append(float(v))
    assert window.test() is None
    window.append(0.0)
    assert window.test() is not None and window.test().n == 20
    for v in range(100):
        window.append(float(v))
    assert len(window) == 50 and window.values[0] == 50.0
    capped = DriftWindow(normal_reference(), DriftRule(), window=10, min_samples=200)
    assert capped.min_samples == 10


def test_reference_std_is_kept_or_read_from_the_quantiles() -> None:
    values = np.random.default_rng(4).normal(scale=2.0, size=20_000)
    summary = summarise(values)
    assert summary["std"] == pytest.approx(values.std())
    old = {k: v for k, v in summary.items() if k != "std"}  # written before `std` was kept
    assert reference_std(old) == pytest.approx(2.0, rel=0.05)


def test_mean_test_needs_significance_and_size() -> None:
    ref = normal_reference()  # mean 0, std 1, n 20,000
    rule = MeanRule(frames_per_sample=10.0, alpha=5e-4, threshold=0.05)
    z = 3.4807  # two-sided 5e-4
    assert rule.critical(500, 20_000, 1.0) == pytest.approx(z * math.sqrt(1 / 50 + 1 / 2000), 1e-3)
    rng = np.random.default_rng(5)
    moved = mean_test(ref, rng.normal(loc=0.8, size=500), rule)
    assert moved.detected and moved.shift == pytest.approx(0.8, abs=0.1)
    assert mean_test(ref, rng.normal(loc=-0.8, size=500), rule).detected  # both directions
    # 500 correlated predictions (50 values): a shift of 0.3 is within the noise.
    assert not mean_test(ref, rng.normal(loc=0.3, size=500), rule).detected
    # 50,000 independent values: significant, but below the threshold.
    tiny = mean_test(ref, rng.normal(loc=0.03, size=50_000), MeanRule(1.0, 5e-4, 0.05))
    assert tiny.limit == 0.05 and not tiny.detected


def test_mean_window_decides_after_min_samples() -> None:
    window = MeanWindow(normal_reference(), MeanRule(), window=50, min_samples=20)
    for _ in range(19):
        window.append(0.0)
    assert window.test() is None
    window.append(0.0)
    assert window.test().n == 20 and len(window) == 20


@pytest.mark.parametrize("bad", [{"frames_per_sample": 0.5}, {"alpha": 1.0}, {"threshold": -1}])
def test_mean_rule_rejects_bad_knobs(bad: dict) -> None:
    with pytest.raises(ValueError):
        MeanRule(**bad)
