"""The drift reference as the service sees it: validation episodes replayed frame by frame.

The service receives a stream one frame at a time and answers with the prediction over its
last ``T`` frames, so a stream of ``L`` frames yields ``L`` windows of ``1, 2, ..., T, T, ...``
frames, each ending at a new frame. The reference of :mod:`curve_core.drift` must be taken on
that same window mix: windows sampled at random lengths and offsets (the training set form)
weigh the short, more uncertain windows differently, and the service's drift monitor then
reports the difference as drift.

- :func:`replay_streams` -- the per-frame predictions the service would answer on each stream
  (each frame encoded once, then ``temporal`` over the last ``T`` embeddings, as
  ``service/inference/runner.py`` does);
- :func:`validation_episodes` and :func:`sessions` -- the windows protocol's validation
  episodes (:func:`curve_lab.experiments.build_benchmark`), each one session from its start;
- :func:`design_effect` -- how many consecutive predictions of a session are worth one
  independent value, which the drift rule (:class:`curve_core.drift.DriftRule`) divides by;
- :func:`replay_reference` and :func:`validation_reference` -- the checkpoint's ``reference``;
- :func:`recompute_reference` -- rewrite an existing checkpoint's ``reference`` (no retraining;
  ``curve reference CHECKPOINT``).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from curve_core.batching import pad_features
from curve_core.checkpoint import load_checkpoint, update_checkpoint_meta
from curve_core.drift import summarise
from curve_core.features import Frame, frame_features
from curve_core.model.curve import CurveModel
from curve_core.uncertain import ERROR_RATE, SHIFT_QUANTILE
from curve_lab.sim import Episode, generate_episodes, get_preset

log = logging.getLogger(__name__)

UNCERTAIN_QUANTILE = 0.9  # curve-v1/v2's `uncertain` flag: above the reference's 90th percentile
ENCODE_CHUNK = 256  # frames per encode_frames call (sorted by node count: little padding)
TEMPORAL_CHUNK = 1024  # windows per temporal call
VALIDATION_SEED_OFFSET = 10  # build_benchmark: split k of the windows protocol at data_seed + 10 k
# Validation episodes replayed: 600 sessions of T frames keep the reference's own variance at a
# twelfth of a 500-prediction window's (600 sessions against its 50); ~12 s on one core.
REFERENCE_EPISODES = 600


@dataclass(frozen=True)
class StreamOutputs:
    """One row per replayed frame ``M``, in stream order.

    Attributes:
        uncertainty: predictive uncertainty the service would answer, ``(M,)`` float64.
        probability: collision probability, ``(M,)`` float64.
        stream: index of the frame's stream, ``(M,)`` int64.
        position: the frame's position in its stream (window length ``min(position + 1, T)``),
            ``(M,)`` int64.
        shift: the window's shift score, ``(M,)`` float64 (``None`` without a fitted density).
    """

    uncertainty: np.ndarray
    probability: np.ndarray
    stream: np.ndarray
    position: np.ndarray
    shift: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.uncertainty)


@torch.inference_mode()
def _encodings(
    model: CurveModel, features: Sequence[np.ndarray]
) -> tuple[np.ndarray, np.ndarray | None]:
    """``encode_frames`` of every frame, in chunks of similar node count: the embeddings
    ``(F, D)`` and the frames' shift distances ``(F,)`` (``None`` without a fitted density)."""
    order = np.argsort([len(f) for f in features], kind="stable")
    out = np.zeros((len(features), model.embedding_dim), dtype=np.float32)  # (F, D)
    shift = np.zeros(len(features), dtype=np.float32) if model.has_shift else None  # (F,)
    for start in range(0, len(order), ENCODE_CHUNK):
        idx = order[start : start + ENCODE_CHUNK]
        x, node_mask = pad_features([features[i] for i in idx])  # (C, N, 15), (C, N)
        encoding = model.encode_frames(x, node_mask)
        out[idx] = encoding.embedding.float().numpy()
        if shift is not None and encoding.shift is not None:
            shift[idx] = encoding.shift.float().numpy()
    return out, shift


@torch.inference_mode()
def _temporal(
    model: CurveModel,
    encodings: tuple[np.ndarray, np.ndarray | None],
    ends: np.ndarray,
    lengths: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """``temporal`` over the windows ``embeddings[end - length + 1 : end + 1]``, left-aligned:
    probability, uncertainty and shift score (``None`` without a fitted density)."""
    embeddings, frame_shift = encodings
    t = model.config.window
    steps = np.arange(t)
    probability, uncertainty, shift = [], [], []
    for start in range(0, len(ends), TEMPORAL_CHUNK):
        end, length = ends[start : start + TEMPORAL_CHUNK], lengths[start : start + TEMPORAL_CHUNK]
        frame_mask = steps[None, :] < length[:, None]  # (B, T)
        rows = np.where(frame_mask, end[:, None] - length[:, None] + 1 + steps[None, :], 0)
        batch = np.where(frame_mask[..., None], embeddings[rows], np.float32(0))  # (B, T, D)
        window_shift = None
        if frame_shift is not None:
            window_shift = torch.from_numpy(np.where(frame_mask, frame_shift[rows], 0))
        pred = model.temporal(torch.from_numpy(batch), torch.from_numpy(frame_mask), window_shift)
        probability.append(pred.probability.double().numpy())
        uncertainty.append(pred.uncertainty.double().numpy())
        if pred.shift is not None:
            shift.append(pred.shift.double().numpy())
    shifts = np.concatenate(shift) if shift else None
    return np.concatenate(probability), np.concatenate(uncertainty), shifts


def replay_streams(model: CurveModel, streams: Sequence[Sequence[Frame]]) -> StreamOutputs:
    """What the service answers for every frame of every stream, posted in order.

    Frame ``k`` of a stream is answered over the window of its last ``min(k + 1, T)`` frames
    (``T = model.config.window``): the windows grow ``1..T`` and then slide. Each frame is
    encoded once, alone, as the service does; the model is put in eval mode.
    """
    if not streams or any(len(s) == 0 for s in streams):
        raise ValueError("need at least one stream, each of at least one frame")
    model.eval()
    anchors, t = model.config.anchors, model.config.window
    features = [frame_features(f, anchors) for s in streams for f in s]
    stream = np.repeat(np.arange(len(streams)), [len(s) for s in streams])  # (M,)
    position = np.concatenate([np.arange(len(s)) for s in streams])  # (M,)
    ends = np.arange(len(features))  # row of each window's last frame, (M,)
    probability, uncertainty, shift = _temporal(
        model, _encodings(model, features), ends, np.minimum(position + 1, t)
    )
    return StreamOutputs(uncertainty, probability, stream, position, shift)


def validation_episodes(data_seed: int, episodes: int, window: int) -> list[Episode]:
    """The source episodes of the windows protocol's validation split (and more of them).

    :func:`curve_lab.experiments.build_benchmark` draws split ``k`` (train, val, test) at
    preset seed ``data_seed + 10 k``, and episode ``i`` depends only on ``(config, i, steps)``,
    so the first ``n_val`` of these are the validation episodes a checkpoint was selected on,
    and the rest are further unseen draws of the same split (never train or test).
    """
    cfg = get_preset("source", seed=data_seed + VALIDATION_SEED_OFFSET, window=window)
    return generate_episodes(cfg, num_episodes=episodes)


def sessions(episodes: Sequence[Episode], session_frames: int | None) -> list[list[Frame]]:
    """Each episode as one session: its first ``session_frames`` frames (``None``: all).

    A session starts where its episode starts, as the replay client's sequences do (the first
    ``T`` steps of an episode, :func:`curve_lab.sim.generate_sequences`): the start of an
    episode differs from its middle (conflicts are timed inside the kept steps), so cutting an
    episode into several sessions would not give the replay client's mix.
    """
    if session_frames is not None and session_frames < 1:
        raise ValueError(f"session_frames must be >= 1, got {session_frames}")
    return [list(ep.frames[:session_frames]) for ep in episodes]


def design_effect(
    outputs: StreamOutputs, summary: dict[str, Any], values: np.ndarray | None = None
) -> float:
    """Predictions of one session worth one independent value, measured on the replay.

    The cluster design effect of the reference CDF at its inner bin edges, at its largest:

    .. math::
        d = \\max_k \\frac{\\sum_s (c_{sk} - L_s p_k)^2}{M p_k (1 - p_k)}

    where :math:`c_{sk}` counts session :math:`s`'s predictions below edge :math:`e_k`,
    :math:`L_s` is its length, :math:`p_k` the fraction of all :math:`M` predictions below
    :math:`e_k`. 1 for independent predictions, :math:`L` for sessions of :math:`L` equal
    ones. The CDF (not the bin indicators, which a session crosses between neighbouring narrow
    bins) is what KS reads, and the largest edge is where a few sessions move it most
    (``docs/drift.md`` has the figures of the shipped models). ``values`` (default:
    ``outputs.uncertainty``) picks the stream.
    """
    values = outputs.uncertainty if values is None else values
    inner = np.asarray(summary["bin_edges"], dtype=np.float64)[1:-1]
    below = (values[:, None] < inner[None, :]).astype(np.float64)  # (M, K-1)
    counts = np.zeros((int(outputs.stream.max()) + 1, len(inner)))  # (S, K-1)
    np.add.at(counts, outputs.stream, below)
    p = below.mean(axis=0)  # (K-1,)
    lengths = np.bincount(outputs.stream)[:, None]  # (S, 1)
    keep = (p > 0) & (p < 1)
    if not keep.any():
        return 1.0
    spread = ((counts - lengths * p) ** 2).sum(axis=0)[keep]  # (K',)
    return max(float(np.max(spread / (len(outputs) * p[keep] * (1 - p[keep])))), 1.0)


def mean_design_effect(outputs: StreamOutputs, values: np.ndarray) -> float:
    """The cluster design effect of the mean of ``values`` (one per replayed frame).

    .. math::
        d = \\frac{\\sum_s \\left(\\sum_{i \\in s} (x_i - \\bar x)\\right)^2}{M \\hat\\sigma^2}

    1 for independent predictions, :math:`L` for sessions of :math:`L` equal ones: what the
    variance of a window's mean is inflated by (:class:`curve_core.drift.MeanRule`).
    """
    centred = values - values.mean()
    var = float(centred.var())
    if var <= 0.0:
        return 1.0
    sums = np.bincount(outputs.stream, weights=centred)  # (S,)
    return max(float((sums**2).sum() / (len(values) * var)), 1.0)


def stream_summary(outputs: StreamOutputs, values: np.ndarray) -> dict[str, Any]:
    """:func:`curve_core.drift.summarise` of one stream with its ``frames_per_sample``: the
    larger of :func:`design_effect` (what KS and PSI read) and :func:`mean_design_effect`."""
    summary = summarise(values)
    effect = max(design_effect(outputs, summary, values), mean_design_effect(outputs, values))
    summary["frames_per_sample"] = round(effect, 3)
    return summary


def replay_reference(
    model: CurveModel, streams: Sequence[Sequence[Frame]], split: str, **replay: Any
) -> dict[str, Any]:
    """The checkpoint's ``reference`` block from the service's answers on ``streams``.

    ``uncertainty`` and ``collision_probability`` carry, beside
    :func:`curve_core.drift.summarise`'s keys, ``frames_per_sample`` (:func:`stream_summary`),
    which the service's drift rules use when the setting is unset; ``replay`` records
    ``replay`` (how the streams were made) and their count.
    """
    out = replay_streams(model, streams)
    uncertainty = stream_summary(out, out.uncertainty)
    block = {
        "n": len(out),
        "split": split,
        "replay": {"sessions": len(streams), "window": model.config.window, **replay},
        "uncertainty": uncertainty,
        "collision_probability": stream_summary(out, out.probability),
        "uncertainty_threshold": float(np.quantile(out.uncertainty, UNCERTAIN_QUANTILE)),
        "uncertainty_threshold_quantile": UNCERTAIN_QUANTILE,
    }
    if out.shift is not None:  # the drift monitor watches the shift score (service/drift.py)
        block["shift"] = stream_summary(out, out.shift)
        block["uncertain_rule"] = {
            "error_rate": ERROR_RATE,
            "shift_quantile": SHIFT_QUANTILE,
            "shift_threshold": float(np.quantile(out.shift, SHIFT_QUANTILE)),
        }
    return block


def validation_reference(
    model: CurveModel,
    data_seed: int = 0,
    episodes: int = REFERENCE_EPISODES,
    session_frames: int | None = None,
) -> dict[str, Any]:
    """:func:`replay_reference` of ``episodes`` validation episodes as sessions.

    ``session_frames`` defaults to the model's window ``T`` (the replay client's sequences);
    ``0`` replays whole episodes (long sessions, which slide past ``T``).
    """
    t = model.config.window
    frames = t if session_frames is None else (session_frames or None)
    streams = sessions(validation_episodes(data_seed, episodes, t), frames)
    return replay_reference(
        model,
        streams,
        "windows validation, replayed frame by frame",
        preset="source",
        data_seed=data_seed,
        episodes=episodes,
        session_frames=frames or max(len(s) for s in streams),
    )


def provenance_defaults(meta: dict[str, Any]) -> tuple[int, int]:
    """``(data_seed, episodes)`` a checkpoint was trained with, as :func:`reference_distribution
    <curve_lab.evaluation.reference_distribution>` uses them: the benchmark's seed and as
    many sessions as its validation split had windows (defaults: 0 and 600)."""
    benchmark = (meta.get("provenance") or {}).get("benchmark") or {}
    episodes = (benchmark.get("val") or {}).get("sequences") or REFERENCE_EPISODES
    return int(benchmark.get("data_seed", 0)), int(episodes)


def recompute_reference(
    checkpoint: str | Path,
    data_seed: int | None = None,
    episodes: int | None = None,
    session_frames: int | None = None,
) -> dict[str, Any]:
    """Rewrite ``checkpoint``'s ``reference`` (weights and sha256 untouched); returns it.

    ``data_seed`` and ``episodes`` default to :func:`provenance_defaults`; ``session_frames``
    as in :func:`validation_reference`.
    """
    loaded = load_checkpoint(checkpoint)
    seed, count = provenance_defaults(loaded.meta)
    seed = seed if data_seed is None else data_seed
    count = count if episodes is None else episodes
    reference = validation_reference(loaded.model, seed, count, session_frames)
    update_checkpoint_meta(checkpoint, reference=reference)
    log.info(
        "%s: reference of %d predictions (%d sessions), frames_per_sample %.2f",
        loaded.json_path,
        reference["n"],
        reference["replay"]["sessions"],
        reference["uncertainty"]["frames_per_sample"],
    )
    return reference
