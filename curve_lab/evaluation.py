"""Evaluations beyond the main table: noise robustness, adaptation, DoTA, reference distribution."""

from __future__ import annotations

import copy
import logging
from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np
import torch

from curve_core.batching import sequences_to_tensors
from curve_core.features import frame_features
from curve_core.model.curve import CurveModel
from curve_lab.dataset import SequenceTensors
from curve_lab.experiments import ProtocolSizes, window_split_counts
from curve_lab.metrics import risk_metrics
from curve_lab.reference import validation_reference
from curve_lab.sim import generate_sequences, get_preset
from curve_lab.train import TrainConfig, fit, predict

log = logging.getLogger(__name__)

NOISE_SIGMAS = (0.0, 0.01, 0.02, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3)  # paper App. D
ADAPTATION_FRACTIONS = (0.0, 0.01, 0.05, 0.1, 1.0)
# Adaptation trains only the temporal module and head (paper App. D); the oracle trains all.
GRAPH_MODULES = (
    "node_encoder",
    "relation_encoder",
    "intervention",
    "gate",
    "scorer",
    "convs",
    "pool",
)


def noise_robustness(
    model: CurveModel, data: SequenceTensors, sigmas: Sequence[float] = NOISE_SIGMAS, seed: int = 0
) -> list[dict[str, float]]:
    """Acc/AUC/MCC under Gaussian box noise (detections only, anchors untouched)."""
    rows = []
    for sigma in sigmas:
        out = predict(model, data, noise_sigma=sigma, noise_seed=seed)
        rows.append({"sigma": sigma, **risk_metrics(out.probability, out.label)})
    return rows


def adaptation(
    source_model: CurveModel,
    train: SequenceTensors,
    val: SequenceTensors,
    test: SequenceTensors,
    train_config: TrainConfig,
    fractions: Sequence[float] = ADAPTATION_FRACTIONS,
    fine_tune_epochs: int = 50,
    oracle_epochs: int = 200,
    seed: int = 0,
    progress: Callable[[str], None] = log.info,
) -> list[dict[str, float]]:
    """Low-data adaptation (paper App. D) from a source-trained model to a target domain.

    0%: zero-shot. Partial fractions: fine-tune the temporal module and head on that share of
    the target's training labels, graph modules frozen. 100%: the oracle, every parameter
    trained from the source weights on all target labels.
    """
    rows = []
    rng = np.random.default_rng(seed)
    order = rng.permutation(len(train))
    for fraction in fractions:
        model = copy.deepcopy(source_model)
        if fraction > 0:
            count = max(2, round(fraction * len(train)))
            subset = train.subset(order[:count].tolist())
            oracle = fraction >= 1.0
            config = replace(
                train_config,
                epochs=oracle_epochs if oracle else fine_tune_epochs,
                patience=oracle_epochs if oracle else fine_tune_epochs,
                freeze=() if oracle else GRAPH_MODULES,
                seed=seed,
            )
            fit(
                model,
                subset,
                val,
                config,
                progress=lambda s, f=fraction: progress(f"[{f:.0%}] {s}"),
            )
        out = predict(model, test)
        rows.append({"fraction": fraction, **risk_metrics(out.probability, out.label)})
    return rows


@torch.inference_mode()
def clip_peak_probabilities(
    model: CurveModel, clips: Sequence, batch_size: int = 256
) -> np.ndarray:
    """Peak collision probability over sliding windows (as the service sees a clip), per clip."""
    model.eval()
    t = model.config.window
    peaks = []
    for clip in clips:
        features = [frame_features(f, model.config.anchors) for f in clip.frames]
        windows = [features[max(0, end - t + 1) : end + 1] for end in range(len(features))]
        best = 0.0
        for start in range(0, len(windows), batch_size):
            x, node_mask, frame_mask = sequences_to_tensors(windows[start : start + batch_size], t)
            output, _ = model(x, node_mask, frame_mask)
            best = max(best, float(output.prediction.probability.max()))
        peaks.append(best)
    return np.asarray(peaks)


def dota_zero_shot(model: CurveModel, clips: Sequence) -> dict[str, object]:
    """AUC of the clip's peak collision probability for ego-involved vs other clips."""
    peaks = clip_peak_probabilities(model, clips)
    label = np.asarray([int(c.ego_involve) for c in clips])
    metrics = risk_metrics(peaks, label)
    return {
        "clips": len(clips),
        "ego_clips": int(label.sum()),
        "auc_peak_probability": metrics["auc"],
        "mean_peak_ego": float(peaks[label == 1].mean()) if label.any() else float("nan"),
        "mean_peak_other": float(peaks[label == 0].mean()) if (label == 0).any() else float("nan"),
    }


CI_CHECK_SET = {"preset": "source", "seed": 4242, "num_sequences": 48}


def ci_check(model: CurveModel) -> dict:
    """Metrics on a small fixed generated set, recorded so CI can reproduce them exactly."""
    spec = CI_CHECK_SET
    seqs = generate_sequences(
        get_preset(spec["preset"], seed=spec["seed"], num_sequences=spec["num_sequences"])
    )
    data = SequenceTensors.from_frames(
        [q.frames for q in seqs], [q.label for q in seqs], model.config.anchors, model.config.window
    )
    out = predict(model, data)
    return {
        **spec,
        **risk_metrics(out.probability, out.label),
        "mean_probability": float(out.probability.mean()),
        "mean_uncertainty": float(out.uncertainty.mean()),
    }


def reference_distribution(model: CurveModel, sizes: ProtocolSizes) -> dict[str, object]:
    """What the service's drift metrics and `uncertain` flag compare against.

    The validation episodes replayed frame by frame as sessions of ``T`` frames, each answered
    as the service answers it (windows of 1..T frames, :mod:`curve_lab.reference`); as many
    sessions as the validation split has windows (``n_val * windows_per_episode``).
    """
    episodes = window_split_counts(sizes)[1] * sizes.windows_per_episode
    return validation_reference(model, data_seed=sizes.data_seed, episodes=max(episodes, 1))
