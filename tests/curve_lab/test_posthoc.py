"""Post-hoc outputs: Platt scaling, calibration metrics, and fitting them on a model."""

from __future__ import annotations

import numpy as np
import pytest

from curve_core.model.curve import CurveModel
from curve_lab import posthoc
from curve_lab.metrics import calibration_metrics, expected_calibration_error, separation_auroc
from curve_lab.posthoc import fit_posthoc, platt_scaling, posthoc_figures
from curve_lab.train import predict
from tests.curve_lab.helpers import toy_sequences
from tests.factories import tiny_config


def _labelled(a: float, b: float, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    z = rng.normal(0, 2, n)
    y = (rng.random(n) < 1 / (1 + np.exp(-(a * z + b)))).astype(int)
    return z, y


def test_platt_scaling_recovers_the_true_map() -> None:
    z, y = _labelled(0.6, -2.0, 20_000, 0)
    a, b = platt_scaling(z, y)
    assert a == pytest.approx(0.6, abs=0.05) and b == pytest.approx(-2.0, abs=0.08)


def test_platt_scaling_refuses_logits_that_rank_backwards() -> None:
    z, y = _labelled(-1.0, 0.0, 2_000, 1)
    with pytest.raises(ValueError, match="do not rank"):
        platt_scaling(z, y)


def test_ece_is_small_for_calibrated_and_large_for_overconfident_probabilities() -> None:
    z, y = _labelled(1.0, -2.0, 20_000, 2)
    calibrated = 1 / (1 + np.exp(-(z - 2.0)))
    assert expected_calibration_error(calibrated, y) < 0.015
    too_high = 1 / (1 + np.exp(-z))  # the prior left out: over-predicts
    figures = calibration_metrics(too_high, y)
    assert figures["ece"] > 0.15 and figures["brier"] > figures["brier_constant"]
    assert calibration_metrics(calibrated, y)["brier"] < figures["brier_constant"]


def test_separation_auroc() -> None:
    assert separation_auroc(np.array([0.0, 1.0]), np.array([2.0, 3.0])) == 1.0
    assert separation_auroc(np.array([2.0, 3.0]), np.array([0.0, 1.0])) == 0.0
    assert np.isnan(separation_auroc(np.array([]), np.array([1.0])))


def test_fit_posthoc_calibrates_the_model_and_fits_its_density() -> None:
    model = CurveModel(tiny_config(window=4)).eval()
    train, val = toy_sequences(48, seed=0, window=4), toy_sequences(32, seed=1, window=4)
    block = fit_posthoc(model, train, val)
    assert block["method"] == "platt" and block["fitted_on"] == "validation"
    assert (model.config.calibration_scale, model.config.calibration_bias) == (
        block["scale"],
        block["bias"],
    )
    assert bool(model.density.fitted)
    assert block["val_ece"]["platt"] <= block["val_ece"]["raw"] + 1e-9
    test, shifted = predict(model, val), predict(model, train)
    assert test.shift is not None and (test.shift >= 0).all()
    figures = posthoc_figures(test, shifted)
    assert {"ece", "brier", "brier_constant", "reliability"} <= set(figures["test"])
    assert {"shift", "shift_negatives", "uncertainty", "probability"} <= set(figures["shift_auroc"])


def test_a_failed_platt_fit_falls_back_to_the_prior_offset(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(logit: np.ndarray, label: np.ndarray) -> tuple[float, float]:
        raise ValueError("the validation logits do not rank")

    monkeypatch.setattr(posthoc, "platt_scaling", refuse)
    model = CurveModel(tiny_config(window=4)).eval()
    train = toy_sequences(48, seed=0, window=4)
    block = fit_posthoc(model, train, toy_sequences(32, seed=1, window=4))
    assert block["method"] == "prior_offset" and block["scale"] == 1.0
    assert block["bias"] == pytest.approx(block["prior_offset"])
    assert model.config.calibration_bias == pytest.approx(block["prior_offset"])
