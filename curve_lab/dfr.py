"""Last-layer retraining on cue-balanced windows (deep feature reweighting, DFR).

Everything below the head's output layer stays frozen. Each training window is seen with
``copies`` counterfactual copies whose light/sign clutter is resampled independently of its
label (:func:`curve_lab.counterfactual.resample_clutter`), so in this data the cue predicts
nothing; the collision logit's output layer is refitted there, full batch, with the relative
consistency term tying each copy's logit to its window's:

.. math::
    \\min_{w, b}\\; \\mathrm{BCE}_{bal}(z) + \\lambda \\frac{\\overline{(z_0 - z_k)^2}}
    {\\mathrm{Var}(z)} + \\gamma \\lVert w \\rVert^2, \\qquad z = h^\\top w + b

on the head's hidden features ``h`` (eval mode). The model's other outputs (the log-variances,
the frame embeddings and so the shift density) are untouched; the calibration is fitted again
afterwards (:func:`curve_lab.posthoc.fit_posthoc`).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from curve_core.model.curve import CurveModel
from curve_lab.counterfactual import ClutterConfig, clutter_pool, consistency_loss, resample_clutter
from curve_lab.dataset import SequenceTensors
from curve_lab.train import balanced_weights


@dataclass(frozen=True)
class DfrConfig:
    """How the output layer is refitted."""

    copies: int = 4  # counterfactual copies per window, beside the window itself
    lambda_consistency: float = 1.0  # weight of the relative consistency term, as in training
    weight_decay: float = 1e-3  # gamma on the squared weights
    max_iter: int = 500  # L-BFGS iterations
    seed: int = 0


@torch.inference_mode()
def head_features(model: CurveModel, data: SequenceTensors, batch_size: int = 256) -> Tensor:
    """The hidden features of the head, ``(S, head_hidden)``, in eval mode."""
    model.eval()
    parts = []
    for batch in data.batches(batch_size):
        output, _ = model(batch.x, batch.node_mask, batch.frame_mask)
        summary = model.temporal_module(output.embeddings, batch.frame_mask)
        parts.append(model.head.net(summary))
    return torch.cat(parts)


def counterfactual_features(model: CurveModel, data: SequenceTensors, config: DfrConfig) -> Tensor:
    """Features of every window and of its copies, ``(copies + 1, S, head_hidden)``."""
    pool = clutter_pool(data)
    generator = torch.Generator().manual_seed(config.seed)
    views = [head_features(model, data)]
    for _ in range(config.copies):
        views.append(head_features(model, resample_clutter(data, pool, ClutterConfig(), generator)))
    return torch.stack(views)


def fit_output_layer(
    features: Tensor, label: Tensor, start: tuple[Tensor, Tensor], config: DfrConfig
) -> tuple[Tensor, Tensor, dict[str, float]]:
    """``(w, b)`` of the collision logit from features ``(V, S, H)`` and labels ``(S,)``,
    started at ``start``; with the final objective's terms."""
    h = features.double()
    views = h.shape[0]
    y = label.double().repeat(views)
    weight = balanced_weights(label)[label].double().repeat(views)
    w = start[0].detach().double().clone().requires_grad_(True)
    b = start[1].detach().double().clone().reshape(()).requires_grad_(True)
    optimiser = torch.optim.LBFGS(
        [w, b], lr=1.0, max_iter=config.max_iter, line_search_fn="strong_wolfe"
    )

    def terms() -> dict[str, Tensor]:
        z = h @ w + b  # (V, S)
        bce = torch.nn.functional.binary_cross_entropy_with_logits(z.reshape(-1), y, weight)
        cons = torch.stack(
            [consistency_loss(_as_mu(z[0]), _as_mu(z[k]), relative=True) for k in range(1, views)]
        ).mean()
        return {"bce": bce, "cons": cons, "l2": w.pow(2).sum()}

    def closure() -> Tensor:
        optimiser.zero_grad()
        t = terms()
        total = t["bce"] + config.lambda_consistency * t["cons"] + config.weight_decay * t["l2"]
        total.backward()
        return total

    with torch.enable_grad():
        optimiser.step(closure)
    with torch.no_grad():
        final = {k: float(v) for k, v in terms().items()}
    return w.detach().float(), b.detach().float(), final


def _as_mu(z: Tensor) -> Tensor:
    """A collision logit ``(S,)`` as the two-class logits ``(S, 2)`` that carry it."""
    return torch.stack([torch.zeros_like(z), z], dim=-1)


def refit_last_layer(
    model: CurveModel, train: SequenceTensors, config: DfrConfig = DfrConfig()
) -> dict[str, float]:
    """Refit the collision logit of ``model``'s output layer in place; return the fit's terms.

    The head's class-0 row is kept and class 1 becomes class 0 plus the fitted ``(w, b)``, so
    ``logits_mu[:, 1] - logits_mu[:, 0] = h^T w + b`` and every reader of the logits agrees.
    """
    layer = model.head.mu
    with torch.no_grad():
        start = (layer.weight[1] - layer.weight[0], layer.bias[1] - layer.bias[0])
    features = counterfactual_features(model, train, config)
    w, b, final = fit_output_layer(features, train.label, start, config)
    with torch.no_grad():
        layer.weight[1] = layer.weight[0] + w
        layer.bias[1] = layer.bias[0] + b
    return final | {"copies": float(config.copies), "windows": float(train.label.numel())}
