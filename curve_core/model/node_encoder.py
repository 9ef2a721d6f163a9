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
        logvar_bias (float, optional): initial bias of the log-variance head (default: ``0``,
            unit variance).
        learn_variance (bool, optional): a learned log-variance head; ``False`` fixes the
            posterior's variance at 1 (``logvar = 0``) (default: ``True``).

    Shapes:
        - input: features ``(F, N, in_dim)``
        - output: ``mu (F, N, latent)``, ``logvar (F, N, latent)`` (training) or ``None``
    """

    def __init__(
        self,
        in_dim: int,
        hidden: int,
        latent: int,
        variational: bool = True,
        logvar_bias: float = 0.0,
        learn_variance: bool = True,
    ) -> None:
        super().__init__()
        self.logvar_bias, self.learn_variance = logvar_bias, learn_variance
        self.in_dim, self.hidden, self.latent, self.variational = (
            in_dim,
            hidden,
            latent,
            variational,
        )
        self.trunk = nn.Sequential(nn.Linear(in_dim, hidden), nn.ReLU())
        self.mu = nn.Linear(hidden, latent)
        self.logvar = nn.Linear(hidden, latent) if variational and learn_variance else None
        self.reset_parameters()

    def reset_parameters(self) -> None:
        self.trunk[0].reset_parameters()
        self.mu.reset_parameters()
        if self.logvar is not None:
            # Start at one variance for every input (unit variance at the default bias).
            nn.init.zeros_(self.logvar.weight)
            nn.init.constant_(self.logvar.bias, self.logvar_bias)

    def forward(self, f: Tensor) -> tuple[Tensor, Tensor | None]:
        h = self.trunk(f)
        mu = self.mu(h)
        if not (self.variational and self.training):
            return mu, None
        logvar = self.logvar(h) if self.logvar is not None else torch.zeros_like(mu)
        return mu, logvar

    def __repr__(self) -> str:
        return (
            f"{self.__class__.__name__}({self.in_dim}, hidden={self.hidden}, "
            f"latent={self.latent}, variational={self.variational}, "
            f"learn_variance={self.learn_variance})"
        )
