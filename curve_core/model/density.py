"""Shift score: how far a window's frames lie from the training distribution.

A class-conditional Gaussian with one shared covariance over per-frame features, fitted after
training on the training split (the Mahalanobis detector of Lee et al., 2018). A frame's
distance is the smallest squared Mahalanobis distance to a class mean, divided by the feature
size ``K``; a window's score is the mean over its valid frames.

Two feature sets (``CurveConfig.shift_features``):

- ``"input_stats"``: what the detector hands the model, before the model decides what to
  ignore: per frame, the mean and the standard deviation over its real nodes of the node
  features ``x``, and the node count (``K = 2 * 15 + 1``);
- ``"embedding"``: the frame-level graph embedding ``g_t`` (the temporal module's input,
  ``K = D``), curve-v3's first choice. A model trained to ignore clutter ignores much of the
  shift with it (docs/model.md, "The shift score").

The scale depends on how many directions the features use, so a checkpoint's reference states
its source quantiles.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn


def input_statistics(x: Tensor, node_mask: Tensor) -> Tensor:
    """Per frame: the mean and standard deviation of ``x`` over real nodes, and their count.

    Shapes: ``x (F, N, C)``, ``node_mask (F, N)`` -> ``(F, 2 C + 1)``.
    """
    nodes = node_mask.to(x.dtype).unsqueeze(-1)  # (F, N, 1)
    count = nodes.sum(dim=1)  # (F, 1)
    mean = (x * nodes).sum(dim=1) / count.clamp_min(1)  # (F, C)
    spread = ((x * x * nodes).sum(dim=1) / count.clamp_min(1) - mean * mean).clamp_min(0).sqrt()
    return torch.cat([mean, spread, count], dim=-1)


def window_shift(frame_shift: Tensor, frame_mask: Tensor) -> Tensor:
    """The mean frame distance over each window's valid frames: ``(B, T), (B, T) -> (B,)``."""
    total = (frame_shift * frame_mask).sum(dim=-1)
    return total / frame_mask.sum(dim=-1).clamp_min(1)


class FrameDensity(nn.Module):
    """Class means ``(C, K)`` and the shared precision ``(K, K)``, as buffers (they are fitted,
    not trained, and travel in the checkpoint's weights)."""

    def __init__(self, dim: int, classes: int = 2) -> None:
        super().__init__()
        self.register_buffer("means", torch.zeros(classes, dim))
        self.register_buffer("precision", torch.eye(dim))
        self.register_buffer("fitted", torch.zeros((), dtype=torch.bool))

    @torch.no_grad()
    def fit(self, features: Tensor, labels: Tensor, shrinkage: float = 1e-2) -> None:
        """Fit on frame features ``(M, K)`` with their window's label ``(M,)``.

        The pooled within-class covariance is shrunk toward its mean variance times the
        identity (``shrinkage`` of the way), so a direction the training frames never vary in
        still has a finite precision.
        """
        x = features.double()
        classes, dim = self.means.shape
        means = torch.stack(
            [x[labels == c].mean(0) if (labels == c).any() else x.mean(0) for c in range(classes)]
        )  # (C, K)
        centred = x - means[labels]
        cov = centred.T @ centred / max(len(x) - classes, 1)  # (K, K)
        target = cov.diagonal().mean() * torch.eye(dim, dtype=cov.dtype)
        cov = (1 - shrinkage) * cov + shrinkage * target
        self.means.copy_(means.float())
        self.precision.copy_(torch.linalg.inv(cov).float())
        self.fitted.fill_(True)

    def forward(self, features: Tensor) -> Tensor:
        """``min_c (f - mu_c)^T P (f - mu_c) / K`` for features ``(..., K)`` -> ``(...)``."""
        diff = features.unsqueeze(-2) - self.means  # (..., C, K)
        squared = torch.einsum("...cd,de,...ce->...c", diff, self.precision, diff)  # (..., C)
        return squared.min(dim=-1).values / self.means.shape[-1]
