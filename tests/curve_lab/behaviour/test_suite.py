"""The suite's logic: a scorer that reads physics passes it, scorers with a known flaw fail
exactly the tests aimed at that flaw, and a real model runs through it deterministically."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import pytest

from curve_core.features import Frame
from curve_core.model.curve import CurveModel
from curve_lab.behaviour.detector import render
from curve_lab.behaviour.edits import CLUTTER_CATEGORIES
from curve_lab.behaviour.scenes import RISKY, closing_lead
from curve_lab.behaviour.scorer import ModelScorer
from curve_lab.behaviour.suite import (
    AUC_EASY,
    AUC_HARD,
    DIRECTIONS,
    EASY_FAMILIES,
    FAST,
    HARD_FAMILIES,
    INVARIANCES,
    Result,
    SuiteSize,
    build_checks,
    invariance,
    logit,
    rank_auc,
    result,
    run_checks,
    run_suite,
    scene_rng,
)
from tests.curve_lab.behaviour.physics import PhysicsScorer
from tests.factories import tiny_config

T = 10
TINY = SuiteSize(scenes_per_family=3, invariance_scenes=4, direction_pairs=4)
CLUTTER_TESTS = {"clutter_added", "clutter_flickering", "clutter_removed", "clutter_moved"}


def verdicts(rows: Sequence[Result], family: str) -> dict[str, bool]:
    """Test name -> passed (every metric of it), for one family."""
    out: dict[str, bool] = {}
    for r in rows:
        if r.family == family:
            out[r.name] = out.get(r.name, True) and r.passed
    return out


@pytest.fixture(scope="module")
def physics_rows() -> list[Result]:
    return run_suite(PhysicsScorer(), T, FAST)


def shifted(scorer: Callable[[Sequence[Frame]], float]) -> Callable:
    """A scorer whose logit is the physics rule's plus ``scorer(window)``."""
    physics = PhysicsScorer()

    def score(windows: Sequence[Sequence[Frame]]) -> np.ndarray:
        z = logit(physics(windows)) + np.array([scorer(w) for w in windows])
        return 1 / (1 + np.exp(-z))

    return score


def test_thresholds_and_the_easy_hard_split_are_the_stated_ones() -> None:
    assert (AUC_EASY, AUC_HARD) == (0.95, 0.85)
    assert set(EASY_FAMILIES) | set(HARD_FAMILIES) == set(RISKY)
    assert not set(EASY_FAMILIES) & set(HARD_FAMILIES)


def test_rows_cover_every_pair_invariance_and_direction(physics_rows: list[Result]) -> None:
    names = [(r.name, r.metric) for r in physics_rows]
    assert len(names) == len(set(names)) == 5 * 4 + 2 * len(INVARIANCES) + len(DIRECTIONS)
    for r in physics_rows:
        expected = AUC_EASY if r.name.split(" > ")[0] in EASY_FAMILIES else AUC_HARD
        if r.family == "functionality":
            assert r.threshold == expected and r.bound == ">="


def test_a_scorer_that_reads_the_physics_passes_every_test(physics_rows: list[Result]) -> None:
    failed = [(r.name, r.metric, r.value) for r in physics_rows if not r.passed]
    assert not failed


def test_a_scorer_that_reads_clutter_fails_the_clutter_tests_only() -> None:
    def clutter(window: Sequence[Frame]) -> float:
        boxes = [d.bbox for f in window for d in f.detections if d.category in CLUTTER_CATEGORIES]
        count = len(boxes) / len(window)
        height = window[0].height
        return 0.3 * count + 2.0 * sum(b[3] / height for b in boxes) / len(window)

    rows = run_suite(shifted(clutter), T, FAST)
    invariance = verdicts(rows, "invariance")
    assert {name for name, ok in invariance.items() if not ok} == CLUTTER_TESTS
    assert all(r.passed for r in rows if r.family != "invariance")


def test_a_scorer_that_reads_detection_order_or_pixels_is_caught() -> None:
    def first_detection(window: Sequence[Frame]) -> float:
        last = window[-1]
        if not last.detections:
            return 0.0
        _, top, _, bottom = last.detections[0].bbox
        return 5.0 * (bottom - top) / last.height

    def pixels(window: Sequence[Frame]) -> float:
        return window[-1].width / 1000

    names = ("detection_order", "track_ids", "resolution", "subpixel_jitter")
    checks = [invariance(name, T, FAST, 0) for name in names]
    order = verdicts(run_checks(checks, shifted(first_detection)), "invariance")
    assert order == {
        "detection_order": False,
        "track_ids": True,
        "resolution": True,
        "subpixel_jitter": True,
    }
    size = verdicts(run_checks(checks, shifted(pixels)), "invariance")
    assert size == {
        "detection_order": True,
        "track_ids": True,
        "resolution": False,
        "subpixel_jitter": True,
    }


def test_a_constant_or_reversed_scorer_fails_functionality_and_direction() -> None:
    constant = run_suite(lambda windows: np.full(len(windows), 0.3), T, TINY)
    assert all(r.value == 0.5 for r in constant if r.family == "functionality")
    assert not any(r.passed for r in constant if r.family in ("functionality", "direction"))
    assert all(r.value == 0.0 for r in constant if r.family == "invariance")
    physics = PhysicsScorer()
    reversed_rows = run_suite(lambda windows: 1 - physics(windows), T, TINY)
    assert not any(r.passed for r in reversed_rows if r.family != "invariance")


def test_scenes_do_not_depend_on_the_suites_size() -> None:
    small = build_checks(T, TINY)[0].windows
    large = build_checks(T, SuiteSize(5, 1, 1))[0].windows
    assert small[0] == large[0] and small[3] == large[5]  # each family's first scenes
    assert build_checks(T, TINY, seed=1)[0].windows[0] != small[0]


def test_rank_auc_logit_and_result() -> None:
    assert rank_auc(np.array([2.0, 3.0]), np.array([1.0, 0.0])) == 1.0
    assert rank_auc(np.array([0.0]), np.array([1.0])) == 0.0
    assert rank_auc(np.array([1.0, 2.0]), np.array([1.0])) == 0.75
    assert np.isnan(rank_auc(np.array([]), np.array([1.0])))
    assert np.isfinite(logit(np.array([0.0, 1.0]))).all()
    assert logit(np.array([0.5]))[0] == 0.0
    assert result("t", "f", "m", 0.95, 0.95, ">=").passed
    assert not result("t", "f", "m", 0.31, 0.3, "<=").passed
    assert not result("t", "f", "m", float("nan"), 0.3, "<=").passed


def test_a_tiny_model_runs_through_the_suite_deterministically() -> None:
    model = CurveModel(tiny_config()).eval()
    window = model.config.window
    first = run_suite(ModelScorer(model), window, TINY)
    again = run_suite(ModelScorer(model), window, TINY)
    assert first == again
    rebatched = run_suite(ModelScorer(model, batch_size=7), window, TINY)
    np.testing.assert_allclose([r.value for r in first], [r.value for r in rebatched], atol=1e-6)
    assert all(np.isfinite(r.value) for r in first)


def test_the_model_scorer_batches_without_changing_a_probability() -> None:
    model = CurveModel(tiny_config(window=10)).eval()
    windows = [render(closing_lead(scene_rng(0, "batching", i), 12)) for i in range(9)]
    together = ModelScorer(model, batch_size=64)(windows)
    alone = np.concatenate([ModelScorer(model, batch_size=1)([w]) for w in windows])
    np.testing.assert_allclose(together, alone, atol=1e-6)
    last_ten = ModelScorer(model)([w[-10:] for w in windows])
    np.testing.assert_allclose(together, last_ten, atol=1e-6)
    assert ((together > 0) & (together < 1)).all()
