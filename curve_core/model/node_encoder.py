"""Stage 1: the variational node encoder q_phi(z_i | f_i) (paper App. B.2)."""

from __future__ import annotations

import torch
from torch import Tensor, nn


def reparameterise(mu: Tensor, logvar: Tensor | None, sample: bool) -> Tensor:
    """z = mu + sigma * eps with sigma = exp(logvar / 2) when sampling; z = mu otherwise."""
    if not sample or logvar is None:
        return mu
    return mu + torch.exp(0.5 * logvar) * torch.randn_like(mu)


class VariationalNodeEncoder(nn.Module):
    """Gaussian posterior over each object's latent, from its 15-dim feature (paper App. B.2).

    .. math::
        \\mu_i = g_\\mu(f_i), \\quad \\log\\sigma_i^2 = g_\\sigma(f_i)

    where :math:`f_i` is the object feature and :math:`g` a two-layer MLP with a shared trunk.

    Args:
        in_dim (int): feature size (15).
        hidden (int): trunk width.
        latent (int): size of :math:`z_i`.
        variational (bool, optional): emit a log-variance head; a deterministic encoder
            (baselines) returns ``logvar=None`` (default: ``True``). At inference
            :math:`z_i = \\mu_i` and only the KL term needs the variance, so eval mode skips it.

    Shapes:
        - input: features ``(F, N, in_dim)``
        - output: ``mu (F, N, latent)``, ``logvar (F, N, latent)`` (training) or ``None``
    """

    def __init__(self, in_dim: int, hidden: int, latent: int, variational: bool = True) -> None:
        super().__init__()
        self.in_dim, self.hidden, self.latent, self.variational = (
            in_dim,
            hidden,
            latent,
            variational,
        )
        self.trunk = nn.Sequential(nn.Linear(in_dim, hidden), nn.ReLU())
        self.mu = nn.Linear(hidden, latent)
        self.logvar = nn.Linear(hidden, latent) if variational else None
        self.reset_parameters()

    def reset_parameters(self) -> None:
        self.trunk[0].reset_parameters()
        self.mu.reset_parameters()
        if self.logvar is not None:
            # Start near unit variance so the KL term and 1/sigma weights begin well scaled.
            nn.init.zeros_(self.logvar.weight)
            nn.init.zeros_(self.logvar.bias)

    def forward(self, f: Tensor) -> tuple[Tensor, Tensor | None]:
        h = self.trunk(f)
        logvar = self.logvar(h) if self.logvar is not None and self.training else None
        return self.mu(h), logvar

    def __repr__(self) -> str:
        return (
            f"{self.__class__.__name__}({self.in_dim}, hidden={self.hidden}, "
            f"latent={self.latent}, variational={self.variational})"
        )
