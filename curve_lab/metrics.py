"""Risk and reliability metrics of the paper's tables (Sec. 4, App. D).

The graph metrics live in the inference core (:mod:`curve_core.graph_stats`): the service
reports them too and must not import scikit-learn.
"""

from __future__ import annotations

import numpy as np
from sklearn.metrics import matthews_corrcoef, roc_auc_score


def risk_metrics(
    probability: np.ndarray, label: np.ndarray, threshold: float = 0.5
) -> dict[str, float]:
    """Acc, AUC and MCC of collision probabilities against labels (AUC is NaN with one class)."""
    probability, label = np.asarray(probability, dtype=float), np.asarray(label, dtype=int)
    predicted = (probability >= threshold).astype(int)
    auc = float(roc_auc_score(label, probability)) if len(np.unique(label)) == 2 else float("nan")
    return {
        "acc": float((predicted == label).mean()),
        "auc": auc,
        "mcc": float(matthews_corrcoef(label, predicted)),
    }


def uncertainty_by_correctness(
    probability: np.ndarray, uncertainty: np.ndarray, label: np.ndarray, threshold: float = 0.5
) -> dict[str, np.ndarray]:
    """The uncertainties of the correct and of the wrong predictions at ``threshold``."""
    correct = (np.asarray(probability) >= threshold).astype(int) == np.asarray(label)
    u = np.asarray(uncertainty, dtype=float)
    return {"correct": u[correct], "wrong": u[~correct]}


def uncertainty_separation(
    probability: np.ndarray, uncertainty: np.ndarray, label: np.ndarray, threshold: float = 0.5
) -> dict[str, float]:
    """Mean uncertainty of correct and of wrong predictions (mu_cor, mu_wro) and their counts."""
    groups = uncertainty_by_correctness(probability, uncertainty, label, threshold)
    cor, wro = groups["correct"], groups["wrong"]
    return {
        "mu_cor": float(cor.mean()) if cor.size else float("nan"),
        "mu_wro": float(wro.mean()) if wro.size else float("nan"),
        "n_cor": int(cor.size),
        "n_wro": int(wro.size),
    }


def expected_calibration_error(probability: np.ndarray, label: np.ndarray, bins: int = 15) -> float:
    """ECE over ``bins`` equal-mass bins: the mass-weighted mean |mean p - positive rate|."""
    probability, label = np.asarray(probability, dtype=float), np.asarray(label, dtype=float)
    order = np.argsort(probability, kind="stable")
    gaps = [
        abs(probability[idx].mean() - label[idx].mean()) * len(idx)
        for idx in np.array_split(order, min(bins, len(order)))
        if len(idx)
    ]
    return float(sum(gaps) / len(probability))


def reliability_bins(
    probability: np.ndarray, label: np.ndarray, bins: int = 15
) -> list[dict[str, float]]:
    """The reliability diagram's points: per equal-mass bin, mean p, positive rate and count."""
    probability, label = np.asarray(probability, dtype=float), np.asarray(label, dtype=float)
    order = np.argsort(probability, kind="stable")
    return [
        {"p": float(probability[i].mean()), "rate": float(label[i].mean()), "n": len(i)}
        for i in np.array_split(order, min(bins, len(order)))
        if len(i)
    ]


def calibration_metrics(probability: np.ndarray, label: np.ndarray) -> dict[str, float]:
    """ECE (15 equal-mass bins), Brier, the Brier of a constant at the base rate, mean p."""
    probability, label = np.asarray(probability, dtype=float), np.asarray(label, dtype=float)
    base = float(label.mean())
    return {
        "ece": expected_calibration_error(probability, label),
        "brier": float(((probability - label) ** 2).mean()),
        "brier_constant": float(((base - label) ** 2).mean()),
        "mean_probability": float(probability.mean()),
        "base_rate": base,
    }


def separation_auroc(inside: np.ndarray, outside: np.ndarray) -> float:
    """AUROC of a score for telling ``outside`` (positives) from ``inside`` values."""
    inside, outside = np.asarray(inside, dtype=float), np.asarray(outside, dtype=float)
    if not (inside.size and outside.size):
        return float("nan")
    y = np.r_[np.zeros(inside.size), np.ones(outside.size)]
    return float(roc_auc_score(y, np.r_[inside, outside]))
