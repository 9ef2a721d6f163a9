"""Training-health figures of a run: is the graph path learning, and on what graph?

- :func:`graph_health`: on a data split, the overlap of the kept edges in training mode with
  those in eval mode (Jaccard), the usage of the reported edge types, and how many out-edges
  the light/sign nodes (the benchmark's spurious cue) keep;
- :func:`relation_spread`: the spread of sigma_ij and of the gate alpha_ij, and the size of the
  prototype correction against the relation mean (CURVE only);
- :func:`training_health`: from :func:`~curve_lab.train.fit`'s history, the first epoch
  after 5 whose KL passes 0.3 and the epochs after 5 with validation AUC < 0.5.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import Tensor

from curve_core.features import CATEGORY_INDEX
from curve_core.model.curve import CurveModel
from curve_lab.dataset import SequenceTensors

CLUTTER = ("light", "sign")  # the categories of the source domain's spurious cue


def _kept(model: CurveModel, x: Tensor, node_mask: Tensor) -> tuple[Tensor, Tensor]:
    """Kept edges ``(F, N, N)`` and the counts of their reported types ``(F, R)``."""
    frames = model.encode_frames(x, node_mask)
    return frames.relations.any(dim=-1), frames.relations.sum(dim=(1, 2)).double()


@torch.inference_mode()
def graph_health(model: CurveModel, data: SequenceTensors) -> dict[str, float]:
    """Train-vs-eval kept-edge Jaccard, type usage and light/sign out-degree on ``data``.

    Returns ``jaccard`` (|A ∩ B| / |A ∪ B| over all kept edges of all frames, A in eval mode and
    B in training mode), ``type_entropy`` (bits, of the reported types of the eval-mode kept
    edges), ``modal_share`` (mean over frames of the share of a frame's edges on its most
    common type), ``clutter_out_degree`` (mean out-edges of a light/sign node) and
    ``clutter_silenced`` (share of light/sign nodes with no out-edge). The training-mode
    graphs are drawn with the RNG state saved and restored, and the model's mode is restored,
    so reading them leaves a training run unchanged.
    """
    was_training, rng = model.training, torch.get_rng_state()
    inter = union = 0
    per_type, shares, clutter_deg = [], [], []
    for batch in data.batches(128):
        x, mask = batch.x[batch.frame_mask], batch.node_mask[batch.frame_mask]  # (F, N, 15)
        kept, types = _kept(model.eval(), x, mask)  # (F, N, N), (F, R)
        kept_train, _ = _kept(model.train(), x, mask)
        inter += int((kept & kept_train).sum())
        union += int((kept | kept_train).sum())
        per_type.append(types.sum(dim=0))
        edges = types.sum(dim=1)  # (F,)
        shares.append(types.max(dim=1).values[edges > 0] / edges[edges > 0])
        clutter = torch.zeros_like(mask)
        for name in CLUTTER:
            clutter |= x[..., 6 + CATEGORY_INDEX[name]] > 0.5  # one-hot after the 6 box dims
        clutter_deg.append(kept.sum(dim=-1)[clutter & mask].double())  # out-degree per node
    torch.set_rng_state(rng)
    model.train(was_training)
    counts = torch.stack(per_type).sum(dim=0) if per_type else torch.zeros(1)  # (R,)
    p = counts[counts > 0] / counts.sum().clamp_min(1)
    degree = torch.cat(clutter_deg) if clutter_deg else torch.zeros(0)
    nan = float("nan")
    return {
        "jaccard": inter / union if union else nan,
        "type_entropy": max(0.0, float(-(p * p.log2()).sum())) if len(p) else nan,
        "modal_share": float(torch.cat(shares).mean()) if shares else nan,
        "clutter_out_degree": float(degree.mean()) if len(degree) else nan,
        "clutter_silenced": float((degree == 0).double().mean()) if len(degree) else nan,
    }


@torch.inference_mode()
def relation_spread(model: CurveModel, data: SequenceTensors) -> dict[str, float]:
    """Mean and std over real pairs of sigma_ij and alpha_ij, and the mean norms of the
    prototype correction ||alpha_ij z_s|| and of mu_ij, in eval mode (CURVE only)."""
    parts: dict[str, list[Tensor]] = {}
    for batch in data.batches(128):
        x, mask = batch.x[batch.frame_mask], batch.node_mask[batch.frame_mask]
        for k, v in model.relation_diagnostics(x, mask).items():
            parts.setdefault(k, []).append(v.double())
    v = {k: torch.cat(p) for k, p in parts.items()}
    return {
        "sigma_mean": float(v["sigma"].mean()),
        "sigma_std": float(v["sigma"].std()),
        "alpha_mean": float(v["alpha"].mean()),
        "alpha_std": float(v["alpha"].std()),
        "correction": float(v["correction"].mean()),
        "mu_norm": float(v["mu_norm"].mean()),
    }


def training_health(history: Sequence[dict[str, float]], kl_level: float = 0.3) -> dict:
    """The training-health figures of ``fit``'s rows (``epoch``, ``kl``, ``val_auc``).

    Returns ``kl_passes_epoch``: the first epoch after 5 whose KL is >= ``kl_level`` (``None``
    if none); ``low_auc_epochs``: the epochs after 5 with validation AUC < 0.5 (healthy
    training: the first by epoch 10, the second empty).
    """
    first = next((int(r["epoch"]) for r in history if r["epoch"] > 5 and r["kl"] >= kl_level), None)
    low = [int(r["epoch"]) for r in history if r["epoch"] > 5 and r["val_auc"] < 0.5]
    late = [r["val_auc"] for r in history if r["epoch"] > 5 and not math.isnan(r["val_auc"])]
    return {
        "kl_passes_epoch": first,
        "low_auc_epochs": low,
        "val_auc_after_5": (min(late), max(late)) if late else None,
    }
