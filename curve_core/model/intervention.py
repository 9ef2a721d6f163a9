"""Stages 3-4: the uncertainty gate and the prototype-based intervention (paper App. B.3)."""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn


def relation_sigma(logvar: Tensor) -> Tensor:
    """Scalar relation uncertainty, the mean standard deviation over channels (App. B.3).

    .. math::
        \\sigma_{ij} = \\frac{1}{|R|} \\sum_r \\exp(\\tfrac{1}{2} \\log\\sigma_{ij,r}^2)

    Shapes: ``(..., R) -> (...)``.
    """
    return torch.exp(0.5 * logvar).mean(dim=-1)


class UncertaintyGate(nn.Module):
    """Maps relation uncertainty to an intervention strength (paper App. B.3).

    .. math::
        \\alpha_{ij} = \\phi(\\sigma_{ij}) \\quad \\text{or} \\quad
        \\alpha_{ij} = \\phi(\\log \\sigma_{ij})

    :math:`\\phi` is a two-layer MLP with a sigmoid output, so :math:`\\alpha_{ij} \\in (0, 1)`.
    Reading :math:`\\log \\sigma_{ij}` lets the gate resolve ratios of uncertainty: near the
    prior every :math:`\\sigma_{ij}` is close to 1, and a gate on :math:`\\sigma_{ij}` itself
    sees an almost constant input (curve-v1: alpha 0.81-0.92).

    Args:
        hidden (int): width of the hidden layer.
        log_input (bool, optional): feed :math:`\\log \\sigma_{ij}` (default: ``False``).

    Shapes:
        - input: ``sigma (...)``
        - output: ``alpha (...)``
    """

    def __init__(self, hidden: int, log_input: bool = False) -> None:
        super().__init__()
        self.hidden, self.log_input = hidden, log_input
        self.net = nn.Sequential(nn.Linear(1, hidden), nn.Tanh(), nn.Linear(hidden, 1))

    def forward(self, sigma: Tensor) -> Tensor:
        u = sigma.log() if self.log_input else sigma  # (...)
        return torch.sigmoid(self.net(u.unsqueeze(-1))).squeeze(-1)

    def __repr__(self) -> str:
        return f"{self.__class__.__name__}(hidden={self.hidden}, log_input={self.log_input})"


class PrototypeIntervention(nn.Module):
    """Residual backdoor-style correction of the relation mean by a prototype dictionary.

    Paper App. B.3:

    .. math::
        a_{ij,k} = \\mathrm{softmax}_k\\big((W_q \\mu_{ij})^\\top (W_k c_k) / \\sqrt{d_a}\\big),
        \\quad
        \\hat{z}_s^{(ij)} = \\sum_k a_{ij,k} c_k, \\quad
        \\tilde{\\mu}_{ij} = \\mu_{ij} + \\alpha_{ij} \\hat{z}_s^{(ij)}

    where :math:`C = \\{c_k\\}_{k=1}^K \\subset R^{|R|}` are learnable prototypes of recurring
    environment modes, :math:`\\alpha_{ij}` is the uncertainty gate and :math:`d_a` the
    attention width (the :math:`1/\\sqrt{d_a}` of scaled dot-product attention is optional; the
    paper has none).

    Args:
        num_relations (int): :math:`|R|`, the space of :math:`\\mu_{ij}` and of the prototypes.
        num_prototypes (int): :math:`K` (paper: 32).
        attention_dim (int): :math:`d_a`, output size of :math:`W_q` and :math:`W_k`.
        init_std (float, optional): std of the prototypes' normal init; at 1.0 the correction
            is larger than :math:`\\mu_{ij}` itself (default: ``1.0``).
        scaled (bool, optional): divide the attention logits by :math:`\\sqrt{d_a}`
            (default: ``False``).

    Shapes:
        - input: ``mu (..., R)``, ``alpha (...)``
        - output: ``mu_tilde (..., R)``, ``attention (..., K)``
    """

    def __init__(
        self,
        num_relations: int,
        num_prototypes: int,
        attention_dim: int,
        init_std: float = 1.0,
        scaled: bool = False,
    ) -> None:
        super().__init__()
        if init_std <= 0:
            raise ValueError(f"init_std must be > 0, got {init_std}")
        self.num_relations, self.num_prototypes = num_relations, num_prototypes
        self.attention_dim, self.init_std, self.scaled = attention_dim, init_std, scaled
        self.C = nn.Parameter(torch.empty(num_prototypes, num_relations))
        self.W_q = nn.Linear(num_relations, attention_dim, bias=False)
        self.W_k = nn.Linear(num_relations, attention_dim, bias=False)
        self.reset_parameters()

    def reset_parameters(self) -> None:
        nn.init.normal_(self.C, std=self.init_std)
        self.W_q.reset_parameters()
        self.W_k.reset_parameters()

    def forward(self, mu: Tensor, alpha: Tensor) -> tuple[Tensor, Tensor]:
        keys = self.W_k(self.C)  # (K, A)
        logits = self.W_q(mu) @ keys.T  # (..., K)
        if self.scaled:
            logits = logits / math.sqrt(self.attention_dim)
        attention = torch.softmax(logits, dim=-1)  # (..., K)
        z_s = attention @ self.C  # (..., R)
        return mu + alpha.unsqueeze(-1) * z_s, attention

    def __repr__(self) -> str:
        return (
            f"{self.__class__.__name__}(num_relations={self.num_relations}, "
            f"num_prototypes={self.num_prototypes}, attention_dim={self.attention_dim}, "
            f"init_std={self.init_std}, scaled={self.scaled})"
        )
