"""Windows of frames to the model's collision probability, batched for one CPU thread."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

import numpy as np
import torch

from curve_core.batching import sequences_to_tensors
from curve_core.features import Frame, frame_features
from curve_core.model.curve import CurveModel


class Scorer(Protocol):
    """Anything that maps windows of frames to their collision probability ``(B,)``."""

    def __call__(self, windows: Sequence[Sequence[Frame]]) -> np.ndarray: ...


class ModelScorer:
    """A model's probability of each window's last frame, as the service computes it."""

    def __init__(self, model: CurveModel, batch_size: int = 128) -> None:
        self.model = model.eval()
        self.batch_size = batch_size

    @property
    def window(self) -> int:
        """Frames ``T`` the model reads."""
        return self.model.config.window

    def __call__(self, windows: Sequence[Sequence[Frame]]) -> np.ndarray:
        """``float64 (B,)`` probabilities; a window longer than ``T`` keeps its last ``T``."""
        anchors = self.model.config.anchors
        features = [[frame_features(f, anchors) for f in w[-self.window :]] for w in windows]
        # Windows of similar size share a batch, so little of it is padding.
        order = np.argsort([max(len(f) for f in w) for w in features], kind="stable")
        out = np.empty(len(windows), dtype=np.float64)
        with torch.inference_mode():
            for start in range(0, len(order), self.batch_size):
                chunk = order[start : start + self.batch_size]
                x, node_mask, frame_mask = sequences_to_tensors(
                    [features[i] for i in chunk], self.window
                )
                output, _ = self.model(x, node_mask, frame_mask)
                out[chunk] = output.prediction.probability.double().numpy()
        return out
