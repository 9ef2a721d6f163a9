"""Reference summaries, PSI and KS distance against hand-computed values."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from curve_core.drift import bin_index, ks_distance, psi, summarise

EPS = 1e-4


def test_summarise_on_0_to_100() -> None:
    s = summarise(np.arange(101), num_bins=4)
    assert s["n"] == 101
    assert s["mean"] == pytest.approx(50.0)
    assert s["quantiles"] == pytest.approx(list(range(101)))
    assert s["bin_edges"] == pytest.approx([0, 25, 50, 75, 100])
    # Bins (-inf, 25), [25, 50), [50, 75), [75, inf): 25, 25, 25 and 26 of the 101 values.
    assert s["fractions"] == pytest.approx([25 / 101, 25 / 101, 25 / 101, 26 / 101])
    json.dumps(s)  # plain floats and ints: the checkpoint JSON holds it as is


def test_summarise_default_bins_are_every_fifth_quantile() -> None:
    values = np.random.default_rng(0).normal(size=1000)
    s = summarise(values)
    assert len(s["quantiles"]) == 101
    assert s["bin_edges"] == pytest.approx(s["quantiles"][::5])
    assert len(s["fractions"]) == 20
    assert sum(s["fractions"]) == pytest.approx(1.0)
    assert s["fractions"] == pytest.approx([0.05] * 20, abs=2e-3)


def test_summarise_ties_drop_repeated_edges() -> None:
    s = summarise([1, 1, 1, 1, 2], num_bins=4)
    assert s["bin_edges"] == [1.0, 2.0]
    assert s["fractions"] == [1.0]
    constant = summarise([3.0, 3.0, 3.0])
    assert constant["bin_edges"] == [3.0, 3.0]
    assert constant["fractions"] == [1.0]


@pytest.mark.parametrize("bad", [[], [1.0, float("nan")], [float("inf")]])
def test_summarise_rejects_empty_or_non_finite(bad: list[float]) -> None:
    with pytest.raises(ValueError):
        summarise(bad)


def test_bin_index_outer_bins_are_open() -> None:
    edges = [0.0, 25.0, 50.0, 75.0, 100.0]
    got = bin_index(edges, np.array([-5.0, 0.0, 24.9, 25.0, 74.9, 75.0, 100.0, 500.0]))
    assert got.tolist() == [0, 0, 0, 1, 2, 3, 3, 3]


def test_psi_of_the_reference_itself_is_zero() -> None:
    values = np.arange(101)
    assert psi(summarise(values, num_bins=4), values) == pytest.approx(0.0)


def test_psi_all_mass_in_one_bin() -> None:
    ref = summarise(np.arange(100), num_bins=4)  # edges 0, 24.75, 49.5, 74.25, 99
    assert ref["fractions"] == pytest.approx([0.25] * 4)
    # q = [1, 0, 0, 0] floored at eps.
    expected = (1 - 0.25) * math.log(1 / 0.25) + 3 * (EPS - 0.25) * math.log(EPS / 0.25)
    assert psi(ref, [1.0, 2.0, 3.0]) == pytest.approx(expected)


def test_psi_two_outer_bins() -> None:
    ref = summarise(np.arange(100), num_bins=4)
    # q = [0.5, 0, 0, 0.5]; values beyond the reference's range land in the outer bins.
    expected = 2 * (0.5 - 0.25) * math.log(0.5 / 0.25) + 2 * (EPS - 0.25) * math.log(EPS / 0.25)
    assert psi(ref, [-10.0, 5.0, 90.0, 1000.0]) == pytest.approx(expected)


@pytest.mark.parametrize(
    ("values", "expected"),
    [
        ([50.0], 0.5),  # F_n jumps 0 -> 1 at 50, F_ref(50) = 0.5
        ([0.0, 100.0], 0.5),  # F_n = 0.5 on [0, 100), F_ref -> 1 at 100
        ([25.0, 75.0], 0.25),
        ([200.0], 1.0),  # beyond the reference: F_n = 0 where F_ref reaches 1
        ([-5.0], 1.0),
        (list(range(101)), 1 / 101),  # the reference's own sample: at 0, F_n = 1/101
    ],
)
def test_ks_distance_against_uniform_reference(values: list[float], expected: float) -> None:
    ref = summarise(np.arange(101))  # quantiles 0..100: F_ref(x) = x / 100 on [0, 100]
    assert ks_distance(ref, values) == pytest.approx(expected)


def test_ks_distance_with_an_atom_in_the_reference() -> None:
    # Quantiles equal 1 up to 75 %, so the interpolated CDF jumps from 0 to 0.75 at x = 1.
    ref = summarise([1, 1, 1, 1, 2])
    assert ks_distance(ref, [1.0]) == pytest.approx(0.25)
    # F_n = 0 below 2 while F_ref rises linearly from 0.75 at 1 to 1 at 2 (left limit at 2).
    assert ks_distance(ref, [2.0]) == pytest.approx(1.0)
    assert ks_distance(ref, [1.0, 2.0]) == pytest.approx(0.5)


def test_ks_and_psi_grow_with_a_shift() -> None:
    rng = np.random.default_rng(1)
    ref = summarise(rng.normal(size=2000))
    same, shifted = rng.normal(size=500), rng.normal(loc=1.0, size=500)
    assert ks_distance(ref, same) < 0.08 < ks_distance(ref, shifted)
    assert psi(ref, same) < 0.1 < psi(ref, shifted)
