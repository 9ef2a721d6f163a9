"""The post-hoc outputs of a trained model: a calibrated probability and the shift density.

Both are fitted after training with the weights frozen, and both are part of the checkpoint:

- the shift density (:mod:`curve_core.model.density`) on the shift features of the training
  split's frames (``CurveConfig.shift_features``), each frame with its window's label;
- Platt scaling ``p = sigmoid(a z + b)`` of the collision logit ``z`` on the validation split.
  Training weights the classes equally, so the raw probability answers "as if half of all
  windows led to contact"; the fitted one refers to the source domain's base rate.
"""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np
import torch
from torch import Tensor

from curve_core.model.curve import CurveModel
from curve_lab.dataset import SequenceTensors
from curve_lab.metrics import (
    calibration_metrics,
    expected_calibration_error,
    reliability_bins,
    separation_auroc,
)
from curve_lab.train import EvalOutputs, predict

log = logging.getLogger(__name__)


@torch.inference_mode()
def frame_shift_features(
    model: CurveModel, data: SequenceTensors, batch_size: int = 256
) -> tuple[Tensor, Tensor]:
    """Every valid frame's shift features ``(M, K)`` (:meth:`CurveModel.shift_features`) and
    its window's label ``(M,)``, in eval mode."""
    model.eval()
    features, labels = [], []
    for batch in data.batches(batch_size):
        frames = batch.frame_mask
        x, node_mask = batch.x[frames], batch.node_mask[frames]  # (M_b, N, 15), (M_b, N)
        embedding = model.encode_frames(x, node_mask).embedding
        features.append(model.shift_features(x, node_mask, embedding))
        labels.append(batch.label[:, None].expand_as(frames)[frames])
    return torch.cat(features), torch.cat(labels)


def platt_scaling(logit: np.ndarray, label: np.ndarray) -> tuple[float, float]:
    """``(a, b)`` minimising the log loss of ``sigmoid(a z + b)`` (L-BFGS, float64).

    Raises:
        ValueError: the fit is not finite or ``a <= 0`` (logits that do not rank the labels).
    """
    z = torch.as_tensor(logit, dtype=torch.float64)
    y = torch.as_tensor(label, dtype=torch.float64)
    params = torch.tensor([1.0, 0.0], dtype=torch.float64, requires_grad=True)
    optimiser = torch.optim.LBFGS([params], lr=1.0, max_iter=200, line_search_fn="strong_wolfe")

    def closure() -> Tensor:
        optimiser.zero_grad()
        loss = torch.nn.functional.binary_cross_entropy_with_logits(params[0] * z + params[1], y)
        loss.backward()
        return loss

    with torch.enable_grad():
        optimiser.step(closure)
    a, b = (float(v) for v in params.detach())
    if not (math.isfinite(a) and math.isfinite(b)) or a <= 0:
        raise ValueError(f"Platt scaling failed (a={a}, b={b}): the validation logits do not rank")
    return a, b


def _sigmoid(z: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-z))


def fit_posthoc(model: CurveModel, train: SequenceTensors, val: SequenceTensors) -> dict[str, Any]:
    """Fit the shift density on ``train`` and the calibration on ``val``, in place.

    Returns the checkpoint's ``calibration`` block: the method, ``a`` and ``b``, the base rates
    and the validation ECE of the raw, prior-corrected and calibrated probability (the prior
    correction ``b = log(pi / (1 - pi))``, ``a = 1``, is the alternative measured beside Platt,
    and the fallback where Platt scaling fails).
    """
    if model.density is not None:
        model.density.fit(*frame_shift_features(model, train))
    model.set_calibration(1.0, 0.0)
    raw = predict(model, val)
    assert raw.logit is not None
    base_train = min(max(float(train.label.float().mean()), 1e-3), 1 - 1e-3)
    prior = math.log(base_train / (1 - base_train))
    method = "platt"
    try:
        a, b = platt_scaling(raw.logit, raw.label)
    except ValueError as exc:  # a model that does not rank on validation: the prior alone
        log.warning("%s; calibrating by the prior offset instead", exc)
        method, a, b = "prior_offset", 1.0, prior
    model.set_calibration(a, b)
    calibrated = _sigmoid(a * raw.logit + b)
    return {
        "method": method,
        "scale": a,
        "bias": b,
        "fitted_on": "validation",
        "base_rate": float(raw.label.mean()),
        "base_rate_train": base_train,
        "prior_offset": prior,
        "val_ece": {
            "raw": expected_calibration_error(raw.probability, raw.label),
            "prior_offset": expected_calibration_error(_sigmoid(raw.logit + prior), raw.label),
            "platt": expected_calibration_error(calibrated, raw.label),
        },
    }


def _error_auroc(out: EvalOutputs, score: np.ndarray) -> float:
    """AUROC of ``score`` for the wrong decisions at 0.5 (NaN without both kinds)."""
    wrong = (out.probability >= 0.5).astype(int) != out.label
    return separation_auroc(score[~wrong], score[wrong])


def posthoc_figures(test: EvalOutputs, shifted: EvalOutputs) -> dict[str, Any]:
    """Calibration (ECE, Brier, reliability) on source test and shifted, and what each output
    (shift score, aleatoric uncertainty, probability) says about shift and about errors."""
    figures: dict[str, Any] = {}
    for name, out in (("test", test), ("shifted", shifted)):
        figures[name] = calibration_metrics(out.probability, out.label) | {
            "reliability": reliability_bins(out.probability, out.label)
        }
    scores = {"uncertainty": (test.uncertainty, shifted.uncertainty)}
    scores["probability"] = (test.probability, shifted.probability)
    if test.shift is not None and shifted.shift is not None:
        scores["shift"] = (test.shift, shifted.shift)
    neg_test, neg_shifted = test.label == 0, shifted.label == 0
    figures["shift_auroc"] = {
        name: separation_auroc(s, t) for name, (s, t) in scores.items()
    } | {f"{name}_negatives": separation_auroc(s[neg_test], t[neg_shifted])
         for name, (s, t) in scores.items()}  # fmt: skip
    figures["error_auroc_shifted"] = {
        name: _error_auroc(shifted, t) for name, (_, t) in scores.items()
    }
    return figures
