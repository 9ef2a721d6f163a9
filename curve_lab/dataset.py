"""Labelled sequences as padded tensors, and their mini-batches."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor

from curve_core.batching import sequences_to_tensors
from curve_core.features import Anchor, Frame, frame_features


@dataclass
class SequenceTensors:
    """``S`` labelled sequences of up to ``T`` frames of up to ``N`` nodes (anchors included).

    Attributes:
        x: features ``(S, T, N, 15)`` float32, zero where padded.
        node_mask: real nodes ``(S, T, N)`` bool.
        frame_mask: real frames ``(S, T)`` bool, left-aligned.
        label: ``(S,)`` int64 in {0, 1}.
    """

    x: Tensor
    node_mask: Tensor
    frame_mask: Tensor
    label: Tensor

    def __len__(self) -> int:
        return self.label.shape[0]

    @classmethod
    def from_frames(
        cls,
        sequences: Sequence[Sequence[Frame]],
        labels: Sequence[int],
        anchors: Sequence[Anchor],
        window: int,
    ) -> SequenceTensors:
        features = [[frame_features(f, anchors) for f in seq] for seq in sequences]
        x, node_mask, frame_mask = sequences_to_tensors(features, window)
        return cls(x, node_mask, frame_mask, torch.as_tensor(list(labels), dtype=torch.long))

    def subset(self, index: Tensor | Sequence[int]) -> SequenceTensors:
        """Sequences at ``index``, trimmed to the largest node count they use."""
        index = torch.as_tensor(index, dtype=torch.long)
        node_mask = self.node_mask[index]
        n = max(int(node_mask.sum(dim=-1).max()) if len(index) else 0, 1)
        return SequenceTensors(
            self.x[index, :, :n], node_mask[:, :, :n], self.frame_mask[index], self.label[index]
        )

    def batches(
        self, batch_size: int, shuffle: bool = False, generator: torch.Generator | None = None
    ) -> Iterator[SequenceTensors]:
        order = (
            torch.randperm(len(self), generator=generator) if shuffle else torch.arange(len(self))
        )
        for start in range(0, len(self), batch_size):
            yield self.subset(order[start : start + batch_size])

    @staticmethod
    def concat(parts: Sequence[SequenceTensors]) -> SequenceTensors:
        """Sequences of several sets in one, padded to the largest node count."""
        n = max(p.x.shape[2] for p in parts)
        return SequenceTensors(
            torch.cat([F.pad(p.x, (0, 0, 0, n - p.x.shape[2])) for p in parts]),
            torch.cat([F.pad(p.node_mask, (0, n - p.node_mask.shape[2])) for p in parts]),
            torch.cat([p.frame_mask for p in parts]),
            torch.cat([p.label for p in parts]),
        )
