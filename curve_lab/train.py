"""Training with model selection on the validation split, and batched evaluation."""

from __future__ import annotations

import copy
import logging
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import numpy as np
import torch

from curve_core.features import add_box_noise
from curve_core.graph_stats import graph_stats
from curve_core.model.curve import CurveModel
from curve_lab.counterfactual import (
    ClutterConfig,
    clutter_pool,
    consistency_loss,
    resample_clutter,
)
from curve_lab.dataset import SequenceTensors
from curve_lab.metrics import risk_metrics, uncertainty_separation

log = logging.getLogger(__name__)


@dataclass
class TrainConfig:
    """Optimisation settings (paper: Adam, lr 1e-4, weight decay 0.1, batch 64, 500 epochs).

    Deviations, measured on the source benchmark (see the model card): Adam's coupled L2 of
    0.1 shrinks every weight faster than the data gradient grows it and the model collapses to
    a constant output (validation AUC 0.5), so the decay is decoupled (AdamW, same 0.1); and
    lr 1e-3, because 500 epochs at 1e-4 do not fit the 30-minute CPU training budget.
    """

    lr: float = 1e-3
    weight_decay: float = 0.1
    batch_size: int = 64
    epochs: int = 200
    patience: int = 40  # stop after this many epochs without a better validation AUC
    seed: int = 0
    grad_clip: float | None = 5.0  # max gradient norm (None: no clipping)
    max_seconds: float | None = None  # wall-clock budget; stops after the epoch that passes it
    # Weight L_pred by inverse class frequency of the training split (source is ~14% positive;
    # unweighted, the model never crosses 0.5 and Acc/MCC degenerate to the majority class).
    balance_classes: bool = True
    # Parameter-name prefixes to freeze (adaptation protocol: only temporal module and head train).
    freeze: tuple[str, ...] = ()
    # Counterfactual clutter (curve_lab/counterfactual.py): every batch is paired with a copy
    # whose light/sign objects are resampled independently of the label, and the pair's
    # collision logits are pulled together by lambda_consistency * mean squared difference.
    clutter_augment: bool = True
    lambda_consistency: float = 1.0
    # Divide the pair's squared gap by the logits' variance (counterfactual.consistency_loss).
    relative_consistency: bool = False
    # Epochs over which the consistency weight ramps linearly from 0 (epoch 1) to its value: at
    # initialisation the clutter edit explains nearly all of the logits' spread, and the
    # relative term, at full weight, can keep the label from ever being learnt.
    consistency_warmup_epochs: int = 0
    # Choose the best epoch on a counterfactual copy of validation (experiments.selection_split).
    select_counterfactual: bool = False
    clutter_max_objects: int = 6

    def to_dict(self) -> dict[str, object]:
        return asdict(self)


@dataclass
class EvalOutputs:
    """Per-sequence predictions and per-frame graph sizes of one evaluation pass."""

    probability: np.ndarray
    uncertainty: np.ndarray
    label: np.ndarray
    num_edges: np.ndarray
    num_nodes: np.ndarray
    logit: np.ndarray | None = None  # the raw collision logit, logits_mu[1] - [0]
    shift: np.ndarray | None = None  # the window's shift score (a fitted shift density only)

    def metrics(self) -> dict[str, float]:
        return {
            **risk_metrics(self.probability, self.label),
            **graph_stats(self.num_edges, self.num_nodes),
        }

    def separation(self) -> dict[str, float]:
        return uncertainty_separation(self.probability, self.uncertainty, self.label)


@dataclass
class TrainResult:
    best_epoch: int
    best_val_auc: float
    epochs_run: int
    seconds: float
    history: list[dict[str, float]] = field(default_factory=list)


EpochHook = Callable[[CurveModel, dict[str, float], EvalOutputs], None]
"""``on_epoch(model, row, val_outputs)``: called by :func:`fit` after each epoch's validation."""


@torch.inference_mode()
def predict(
    model: CurveModel,
    data: SequenceTensors,
    batch_size: int = 128,
    noise_sigma: float = 0.0,
    noise_seed: int = 0,
) -> EvalOutputs:
    """Evaluate in eval mode; ``noise_sigma > 0`` applies the App. D box noise to detections."""
    was_training = model.training
    model.eval()
    rng = np.random.default_rng(noise_seed)
    anchors = model.config.num_anchors
    out: dict[str, list[np.ndarray]] = {k: [] for k in ("p", "u", "y", "e", "n", "z", "s")}
    for batch in data.batches(batch_size):
        x = batch.x
        if noise_sigma > 0:
            detections = batch.node_mask.clone()
            detections[..., :anchors] = False  # anchors are constants, not observations
            x = torch.from_numpy(add_box_noise(x.numpy(), noise_sigma, rng, detections.numpy()))
        output, _ = model(x, batch.node_mask, batch.frame_mask)
        out["p"].append(output.prediction.probability.numpy())
        out["z"].append(output.prediction.logit.numpy())
        out["u"].append(output.prediction.uncertainty.numpy())
        if output.prediction.shift is not None:
            out["s"].append(output.prediction.shift.numpy())
        out["y"].append(batch.label.numpy())
        out["e"].append(output.frames.num_edges().numpy())
        out["n"].append(output.frames.num_nodes().numpy())
    model.train(was_training)
    p, u, y, e, n, z = (np.concatenate(out[k]) for k in ("p", "u", "y", "e", "n", "z"))
    s = np.concatenate(out["s"]) if out["s"] else None
    return EvalOutputs(p, u, y, e, n, logit=z, shift=s)


def _trainable(model: CurveModel, freeze: tuple[str, ...]) -> list[torch.nn.Parameter]:
    params = []
    for name, p in model.named_parameters():
        p.requires_grad_(not name.startswith(freeze))
        if p.requires_grad:
            params.append(p)
    return params


def balanced_weights(label: torch.Tensor) -> torch.Tensor:
    """Inverse-frequency class weights ``n / (2 n_c)`` (1 for a class that is absent)."""
    counts = torch.bincount(label, minlength=2).float()
    return torch.where(counts > 0, len(label) / (2 * counts.clamp_min(1)), torch.ones(2))


def consistency_weight(config: TrainConfig, epoch: int) -> float:
    """lambda_consistency at ``epoch`` (from 1): ramped over the warm-up epochs, then constant."""
    if config.consistency_warmup_epochs <= 0:
        return config.lambda_consistency
    return config.lambda_consistency * min(1.0, (epoch - 1) / config.consistency_warmup_epochs)


def _step_loss(
    model: CurveModel,
    batch: SequenceTensors,
    class_weight: torch.Tensor | None,
    config: TrainConfig,
    pool: torch.Tensor | None,
    generator: torch.Generator,
    consistency_weight: float,
) -> tuple[torch.Tensor, dict[str, float]]:
    """One batch's objective and its terms; with clutter augmentation the batch and its
    counterfactual copy go through one forward pass and the pair's logits are tied."""
    if pool is None:
        _, loss = model(batch.x, batch.node_mask, batch.frame_mask, batch.label, class_weight)
        return loss.total, loss.as_floats()
    clutter = ClutterConfig(max_objects=config.clutter_max_objects)
    edited = resample_clutter(batch, pool, clutter, generator)
    both = SequenceTensors.concat([batch, edited])
    output, loss = model(both.x, both.node_mask, both.frame_mask, both.label, class_weight)
    logits, edited_logits = output.prediction.logits_mu.chunk(2)
    cons = consistency_loss(logits, edited_logits, config.relative_consistency)
    total = loss.total + consistency_weight * cons
    return total, {**loss.as_floats(), "total": float(total.detach()), "cons": float(cons.detach())}


def fit(
    model: CurveModel,
    train: SequenceTensors,
    val: SequenceTensors,
    config: TrainConfig,
    progress: Callable[[str], None] = log.info,
    on_epoch: EpochHook | None = None,
) -> TrainResult:
    """Train with AdamW; keep the weights of the epoch with the best validation AUC.

    ``on_epoch(model, row, val_outputs)`` runs after each epoch's validation, before model
    selection, with that epoch's mean losses and ``val_auc`` and the validation predictions
    (a hook for diagnostics, ``curve_lab/bench/training_probe``).

    Ties in AUC (to 4 decimals) go to the higher validation MCC, so a model that ranks
    perfectly but sits on the wrong side of 0.5 is not preferred over one that does both.
    """
    torch.manual_seed(config.seed)
    generator = torch.Generator().manual_seed(config.seed)
    optimiser = torch.optim.AdamW(
        _trainable(model, config.freeze), lr=config.lr, weight_decay=config.weight_decay
    )
    best_state, best_key, best_epoch = copy.deepcopy(model.state_dict()), (-math.inf, 0.0), 0
    history: list[dict[str, float]] = []
    class_weight = balanced_weights(train.label) if config.balance_classes else None
    pool = None
    if config.clutter_augment:
        try:
            pool = clutter_pool(train)
        except ValueError as exc:  # e.g. an adaptation set without lights or signs
            progress(f"no clutter augmentation: {exc}")
    start = time.monotonic()
    epoch = 0
    for epoch in range(1, config.epochs + 1):
        model.train()
        sums: dict[str, float] = {}
        batches = 0
        weight = consistency_weight(config, epoch)
        for batch in train.batches(config.batch_size, shuffle=True, generator=generator):
            total, terms = _step_loss(model, batch, class_weight, config, pool, generator, weight)
            optimiser.zero_grad(set_to_none=True)
            total.backward()
            if config.grad_clip is not None:
                torch.nn.utils.clip_grad_norm_(model.parameters(), config.grad_clip)
            optimiser.step()
            for k, v in terms.items():
                sums[k] = sums.get(k, 0.0) + v
            batches += 1
        val_outputs = predict(model, val)
        val_metrics = val_outputs.metrics()
        val_auc = val_metrics["auc"] if not math.isnan(val_metrics["auc"]) else val_metrics["acc"]
        row = {"epoch": epoch, **{k: v / batches for k, v in sums.items()}, "val_auc": val_auc}
        history.append(row)
        if on_epoch is not None:
            on_epoch(model, row, val_outputs)
        key = (round(val_auc, 4), val_metrics["mcc"])
        if key > best_key:
            best_state, best_key, best_epoch = copy.deepcopy(model.state_dict()), key, epoch
        elapsed = time.monotonic() - start
        left = elapsed / epoch * (config.epochs - epoch)
        # One class in validation has no AUC: selection runs on accuracy, and the log says so.
        one_class = math.isnan(val_metrics["auc"])
        shown = f"n/a (one class; acc {val_auc:.4f})" if one_class else f"{val_auc:.4f}"
        progress(
            f"epoch {epoch}/{config.epochs} loss {row['total']:.4f} (pred {row['pred']:.4f} "
            f"unc {row['unc']:.4f} div {row['div']:.3f} kl {row['kl']:.3f} "
            f"cons {row.get('cons', 0.0):.4f}) "
            f"val_auc {shown} best {best_key[0]:.4f}@{best_epoch} "
            f"elapsed {elapsed:.0f}s left<={left:.0f}s"
        )
        if epoch - best_epoch >= config.patience:
            progress(f"early stop: no validation improvement for {config.patience} epochs")
            break
        if config.max_seconds is not None and elapsed >= config.max_seconds:
            progress(f"time budget of {config.max_seconds:.0f}s reached")
            break
    model.load_state_dict(best_state)
    model.eval()
    for p in model.parameters():
        p.requires_grad_(True)
    return TrainResult(best_epoch, best_key[0], epoch, time.monotonic() - start, history)
