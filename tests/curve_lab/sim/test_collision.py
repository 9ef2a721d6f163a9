"""SAT footprint test against an independent polygon-overlap check."""

from __future__ import annotations

import math

import numpy as np
import pytest

from curve_lab.sim.collision import rect_corners, rects_intersect
from tests.curve_lab.sim.sim_reference import reference_overlap


def test_corners_counter_clockwise_and_sized() -> None:
    c = rect_corners(1.0, 2.0, math.pi / 2, 4.0, 2.0)
    np.testing.assert_allclose(c, [[0.0, 4.0], [0.0, 0.0], [2.0, 0.0], [2.0, 4.0]], atol=1e-12)


@pytest.mark.parametrize(
    ("b", "expected"),
    [
        ((4.5, 0.0, 0.0), True),  # bumpers touch exactly
        ((4.51, 0.0, 0.0), False),
        ((0.0, 1.8, 0.0), True),  # sides touch
        ((3.0, 1.0, 0.3), True),
        # A 2 m square turned 45 degrees off the ego's front-left corner: the ego's axes do not
        # separate it, only the square's own diagonal axis does (1.06 m > 1 m half side).
        ((2.25 + 0.75, 0.9 + 0.75, math.pi / 4), False),
        ((2.25 + 0.68, 0.9 + 0.68, math.pi / 4), True),
    ],
)
def test_hand_cases(b: tuple[float, float, float], expected: bool) -> None:
    ego = rect_corners(0.0, 0.0, 0.0, 4.5, 1.8)
    other = rect_corners(b[0], b[1], b[2], 4.5 if b[2] == 0 else 2.0, 1.8 if b[2] == 0 else 2.0)
    assert bool(rects_intersect(ego, other)) is expected
    assert reference_overlap(ego, other) is expected


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_sat_agrees_with_reference(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = 400
    a = rect_corners(
        rng.uniform(-2, 2, n),
        rng.uniform(-2, 2, n),
        rng.uniform(-np.pi, np.pi, n),
        rng.uniform(0.4, 6, n),
        rng.uniform(0.4, 2.5, n),
    )
    b = rect_corners(
        rng.uniform(-5, 5, n),
        rng.uniform(-5, 5, n),
        rng.uniform(-np.pi, np.pi, n),
        rng.uniform(0.4, 6, n),
        rng.uniform(0.4, 2.5, n),
    )
    ours = rects_intersect(a, b)
    ref = np.array([reference_overlap(a[k], b[k]) for k in range(n)])
    assert 0.2 < ref.mean() < 0.8  # both outcomes well represented
    np.testing.assert_array_equal(ours, ref)
