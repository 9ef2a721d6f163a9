"""Shift score: how far a window's frame embeddings lie from the training distribution.

A class-conditional Gaussian with one shared covariance over the frame-level graph embeddings
``g_t`` (the temporal module's input), fitted after training on the training split (the
Mahalanobis detector of Lee et al., 2018). A frame's distance is the smallest squared
Mahalanobis distance to a class mean, divided by the embedding size ``D``; a window's score is
the mean over its valid frames. The scale depends on how many directions the embeddings use
(ReLU outputs leave many near zero), so a checkpoint's reference states its source quantiles.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn


class EmbeddingDensity(nn.Module):
    """Class means ``(C, D)`` and the shared precision ``(D, D)``, as buffers (they are fitted,
    not trained, and travel in the checkpoint's weights)."""

    def __init__(self, dim: int, classes: int = 2) -> None:
        super().__init__()
        self.register_buffer("means", torch.zeros(classes, dim))
        self.register_buffer("precision", torch.eye(dim))
        self.register_buffer("fitted", torch.zeros((), dtype=torch.bool))

    @torch.no_grad()
    def fit(self, embeddings: Tensor, labels: Tensor, shrinkage: float = 1e-2) -> None:
        """Fit on frame embeddings ``(M, D)`` with their window's label ``(M,)``.

        The pooled within-class covariance is shrunk toward its mean variance times the
        identity (``shrinkage`` of the way), so a direction the training frames never vary in
        still has a finite precision.
        """
        x = embeddings.double()
        classes, dim = self.means.shape
        means = torch.stack(
            [x[labels == c].mean(0) if (labels == c).any() else x.mean(0) for c in range(classes)]
        )  # (C, D)
        centred = x - means[labels]
        cov = centred.T @ centred / max(len(x) - classes, 1)  # (D, D)
        target = cov.diagonal().mean() * torch.eye(dim, dtype=cov.dtype)
        cov = (1 - shrinkage) * cov + shrinkage * target
        self.means.copy_(means.float())
        self.precision.copy_(torch.linalg.inv(cov).float())
        self.fitted.fill_(True)

    def frame_distance(self, g: Tensor) -> Tensor:
        """``min_c (g - mu_c)^T P (g - mu_c) / D`` for embeddings ``(..., D)`` -> ``(...)``."""
        diff = g.unsqueeze(-2) - self.means  # (..., C, D)
        squared = torch.einsum("...cd,de,...ce->...c", diff, self.precision, diff)  # (..., C)
        return squared.min(dim=-1).values / self.means.shape[-1]

    def forward(self, embeddings: Tensor, frame_mask: Tensor) -> Tensor:
        """Window scores ``(B,)`` from embeddings ``(B, T, D)`` and ``frame_mask (B, T)``."""
        distance = self.frame_distance(embeddings) * frame_mask  # (B, T)
        return distance.sum(-1) / frame_mask.sum(-1).clamp_min(1)
