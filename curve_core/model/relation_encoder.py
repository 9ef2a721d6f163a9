"""Stage 2: the variational relation encoder q_psi(z_ij | z_i, z_j) (paper App. B.2)."""

from __future__ import annotations

import torch
from torch import Tensor, nn


class VariationalRelationEncoder(nn.Module):
    """Gaussian posterior over every ordered pair's relation embedding (paper App. B.2).

    .. math::
        \\mu_{ij} = h_\\mu([z_i; z_j]), \\quad \\log\\sigma_{ij}^2 = h_\\sigma([z_i; z_j])

    where :math:`[\\cdot;\\cdot]` is concatenation and :math:`h` a two-layer MLP whose output has
    one channel per relation type (SPEC decision: :math:`\\mu_{ij} \\in R^{|R|}`). The first
    layer on the concatenation equals :math:`W_s z_i + W_t z_j + b`, so it is computed per node
    and broadcast over pairs instead of materialising ``(N, N, 2D)`` inputs.

    Args:
        latent (int): size of :math:`z_i`.
        hidden (int): width of the hidden layer.
        num_relations (int): :math:`|R|`.
        variational (bool, optional): emit a log-variance head (default: ``True``).
        logvar_bias (float, optional): initial bias of the log-variance head (default: ``0``).
        learn_variance (bool, optional): a learned log-variance head; ``False`` fixes the
            variance at 1 (``logvar = 0``) (default: ``True``).

    Shapes:
        - input: node latents ``(F, N, latent)``
        - output: ``mu (F, N, N, R)``, ``logvar (F, N, N, R)`` or ``None``; index ``[f, i, j]``
          is the relation from source ``i`` to target ``j``.
    """

    def __init__(
        self,
        latent: int,
        hidden: int,
        num_relations: int,
        variational: bool = True,
        logvar_bias: float = 0.0,
        learn_variance: bool = True,
    ) -> None:
        super().__init__()
        self.logvar_bias, self.learn_variance = logvar_bias, learn_variance
        self.latent, self.hidden, self.num_relations = latent, hidden, num_relations
        self.variational = variational
        self.source = nn.Linear(latent, hidden)
        self.target = nn.Linear(latent, hidden, bias=False)
        self.mu = nn.Linear(hidden, num_relations)
        self.logvar = nn.Linear(hidden, num_relations) if variational and learn_variance else None
        self.reset_parameters()

    def reset_parameters(self) -> None:
        for layer in (self.source, self.target, self.mu):
            layer.reset_parameters()
        if self.logvar is not None:
            nn.init.zeros_(self.logvar.weight)
            nn.init.constant_(self.logvar.bias, self.logvar_bias)

    def forward(self, z: Tensor) -> tuple[Tensor, Tensor | None]:
        pair = self.source(z).unsqueeze(2) + self.target(z).unsqueeze(1)  # (F, N, N, H)
        hidden = pair.relu()
        mu = self.mu(hidden)  # (F, N, N, R)
        if not self.variational:
            return mu, None
        return mu, self.logvar(hidden) if self.logvar is not None else torch.zeros_like(mu)

    def __repr__(self) -> str:
        return (
            f"{self.__class__.__name__}({self.latent}, hidden={self.hidden}, "
            f"num_relations={self.num_relations}, variational={self.variational}, "
            f"learn_variance={self.learn_variance})"
        )
