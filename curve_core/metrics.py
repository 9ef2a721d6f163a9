"""Risk, graph and reliability metrics of the paper's tables (Sec. 4, App. D)."""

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


def graph_stats(num_edges: np.ndarray, num_nodes: np.ndarray) -> dict[str, float]:
    """Avg Deg, Avg Edges and Std Edges over frames.

    Avg Deg is the mean over frames of ``2 E / N``: each directed edge counts at both its
    endpoints, the usual average degree (SPEC: CURVE's 5.78 is about 2K). Std Edges is the
    population standard deviation of the per-frame edge count.
    """
    edges, nodes = np.asarray(num_edges, dtype=float), np.asarray(num_nodes, dtype=float)
    if edges.size == 0:
        return {"avg_degree": 0.0, "avg_edges": 0.0, "std_edges": 0.0}
    return {
        "avg_degree": float(np.mean(2.0 * edges / np.maximum(nodes, 1.0))),
        "avg_edges": float(edges.mean()),
        "std_edges": float(edges.std()),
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
