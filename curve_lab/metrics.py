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
