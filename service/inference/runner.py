"""The model's work for a batch of jobs: encode every new frame at once, then every window."""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from curve_core.batching import pad_features
from curve_core.checkpoint import Checkpoint
from curve_core.graph import edge_blocks
from curve_core.model.compiled import Backend, InferencePath
from curve_core.uncertain import UncertainRule
from service.records import History

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class JobResult:
    """What one job gets back: per new frame its embedding, its shift distance and its
    ``EDGE_DTYPE`` block."""

    embeddings: np.ndarray  # float32 (F, D)
    frame_shifts: np.ndarray  # float32 (F,), NaN without a shift density
    edges: tuple[np.ndarray, ...]  # F blocks (E_f,)
    probability: float
    uncertainty: float
    shift_score: float | None  # None: the checkpoint has no shift density
    uncertain: bool  # curve_core.uncertain.UncertainRule of the checkpoint


Job = tuple[Sequence[np.ndarray], History]
"""New frames' features ``[(N_f, 15), ...]`` and what the frames before them cached."""


class ModelRunner:
    """A loaded checkpoint in eval mode, and what the service needs to know of it.

    The model runs on its inference path (``curve_core.model.compiled``, tested equal to the
    eager model within 1e-5), or on the eager reference where the checkpoint has none (logged)
    or ``backend`` asks for it.

    Args:
        checkpoint (Checkpoint): loaded and verified by ``load_checkpoint``.
        backend (str, optional): ``InferencePath``'s backend (``CURVE_MODEL_BACKEND``)
            (default: ``"torchscript"``).
    """

    def __init__(self, checkpoint: Checkpoint, backend: Backend = "torchscript") -> None:
        self.checkpoint = checkpoint
        self.model = checkpoint.model.eval()
        self.path = InferencePath(self.model, backend)
        log.info("model %s runs on the %s path", checkpoint.name, self.path.backend)
        self.config = checkpoint.config
        self.reference: dict[str, Any] | None = checkpoint.meta.get("reference")
        self.uncertain_rule = UncertainRule.from_reference(self.reference)
        self.has_shift_score = self.model.has_shift

    @property
    def window(self) -> int:
        """T: frames per rolling window."""
        return self.config.window

    @torch.inference_mode()
    def compute(self, jobs: Sequence[Job]) -> list[JobResult]:
        """Run a batch: one ``encode_frames`` over every job's new frames, one ``temporal``.

        Each job's window is its last ``T`` frames (history then new), left-aligned. The
        result for a job does not depend on the other jobs of the batch (tested).
        """
        flat = [f for features, _ in jobs for f in features]
        x, node_mask = pad_features(flat)  # (F, N, 15), (F, N)
        encoding = self.path.encode_frames(x, node_mask)
        embeddings = encoding.embedding.float().numpy()  # (F, D)
        frame_shifts = np.full(len(flat), np.nan, np.float32)  # (F,)
        if encoding.shift is not None:
            frame_shifts = encoding.shift.float().numpy()
        edges = edge_blocks(encoding)
        windows, spans, start = [], [], 0
        for features, history in jobs:
            end = start + len(features)
            spans.append((start, end))
            windows.append(history.then(embeddings[start:end], frame_shifts[start:end]))
            start = end
        t = min(max(len(w.embeddings) for w in windows), self.window)
        batch = np.zeros((len(jobs), t, embeddings.shape[1]), dtype=np.float32)  # (B, T, D)
        distances = np.zeros((len(jobs), t), dtype=np.float32)  # (B, T), the frames' shift
        frame_mask = np.zeros((len(jobs), t), dtype=bool)  # (B, T), left-aligned
        for b, w in enumerate(windows):
            n = min(len(w.embeddings), t)
            batch[b, :n], distances[b, :n] = w.embeddings[-n:], w.shifts[-n:]
            frame_mask[b, :n] = True
        pred = self.path.temporal(
            torch.from_numpy(batch),
            torch.from_numpy(frame_mask),
            torch.from_numpy(distances) if encoding.shift is not None else None,
        )
        shifts = [None] * len(jobs) if pred.shift is None else pred.shift.tolist()
        rule = self.uncertain_rule
        return [
            JobResult(
                embeddings[s:e].copy(),
                frame_shifts[s:e].copy(),
                tuple(edges[s:e]),
                p,
                u,
                z,
                rule.flags(p, u, z),
            )
            for (s, e), p, u, z in zip(
                spans, pred.probability.tolist(), pred.uncertainty.tolist(), shifts, strict=True
            )
        ]
