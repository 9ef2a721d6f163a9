"""Frames to padded model tensors: anchors first, then detections, zero rows for padding."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from torch import Tensor

from curve_core.features import FEATURE_DIM


def pad_features(
    features: Sequence[np.ndarray], num_nodes: int | None = None
) -> tuple[Tensor, Tensor]:
    """Stack per-frame feature arrays ``(N_f, 15)`` into ``x (F, N, 15)`` and ``node_mask (F, N)``.

    ``N`` is the largest ``N_f`` unless ``num_nodes`` asks for more.
    """
    n = max((len(f) for f in features), default=0)
    n = max(n, num_nodes or 0)
    x = np.zeros((len(features), n, FEATURE_DIM), dtype=np.float32)
    mask = np.zeros((len(features), n), dtype=bool)
    for i, f in enumerate(features):
        x[i, : len(f)] = f
        mask[i, : len(f)] = True
    return torch.from_numpy(x), torch.from_numpy(mask)


def sequences_to_tensors(
    sequences: Sequence[Sequence[np.ndarray]], window: int
) -> tuple[Tensor, Tensor, Tensor]:
    """Sequences of per-frame features (1..window frames each) -> left-aligned batch tensors.

    Returns ``x (B, T, N, 15)``, ``node_mask (B, T, N)``, ``frame_mask (B, T)`` with
    ``T = window``; a sequence longer than ``window`` keeps its last ``window`` frames.
    """
    trimmed = [list(seq)[-window:] for seq in sequences]
    if any(len(seq) == 0 for seq in trimmed):
        raise ValueError("every sequence needs at least one frame")
    flat, mask_n = pad_features([f for seq in trimmed for f in seq])
    b, n = len(trimmed), flat.shape[1]
    x = torch.zeros(b, window, n, FEATURE_DIM)
    node_mask = torch.zeros(b, window, n, dtype=torch.bool)
    frame_mask = torch.zeros(b, window, dtype=torch.bool)
    start = 0
    for i, seq in enumerate(trimmed):
        x[i, : len(seq)] = flat[start : start + len(seq)]
        node_mask[i, : len(seq)] = mask_n[start : start + len(seq)]
        frame_mask[i, : len(seq)] = True
        start += len(seq)
    return x, node_mask, frame_mask
