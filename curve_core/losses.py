"""The training objective of paper App. C.

.. math::
    L = L_{pred} + \\lambda_{unc} L_{unc} + \\lambda_{div} L_{div} + \\lambda_{KL} L_{KL}

with :math:`\\lambda_{unc} = 1`, :math:`\\lambda_{div} = 10^{-2}`, :math:`\\lambda_{KL} = 10^{-3}`;
config version 2 adds :math:`\\lambda_{sparse} L_{sparse}`, the mean score over candidate pairs
(``docs/model.md``), and optional free bits in :math:`L_{KL}`.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor

from curve_core.model.temporal import predictive_uncertainty


@dataclass
class LossTerms:
    """The total loss and its unweighted terms (scalars)."""

    total: Tensor
    pred: Tensor
    unc: Tensor
    div: Tensor
    kl: Tensor  # the plain KL, also when free bits change what is optimised
    sparse: Tensor  # L_sparse, mean s_ij over candidate pairs (0 when lambda_sparse = 0)
    kl_mu: Tensor  # the means' part of the KL, 0.5 ||mu||^2 per posterior (monitoring only)

    def as_floats(self) -> dict[str, float]:
        return {
            name: float(getattr(self, name).detach())
            for name in ("total", "pred", "unc", "div", "kl", "sparse", "kl_mu")
        }


def aleatoric_cross_entropy(
    logits_mu: Tensor,
    logits_logvar: Tensor,
    target: Tensor,
    noise: Tensor,
    class_weight: Tensor | None = None,
) -> Tensor:
    """Monte-Carlo aleatoric cross-entropy, L_pred (App. C.1).

    .. math::
        L_{pred} = \\frac{1}{M} \\sum_m \\mathrm{CE}(\\mu + \\epsilon^{(m)} \\odot
        \\exp(\\tfrac{1}{2} \\log\\sigma^2), Y)

    Reduction: mean over samples and over the batch (weighted by ``class_weight[y]`` when
    given, as ``torch.nn.functional.cross_entropy`` does).

    Args:
        logits_mu (Tensor): ``(B, C)``.
        logits_logvar (Tensor): ``(B, C)``.
        target (Tensor): class indices ``(B,)``.
        noise (Tensor): :math:`\\epsilon`, ``(M, B, C)`` standard normal draws.
        class_weight (Tensor, optional): ``(C,)`` per-class weights, e.g. inverse class
            frequencies for the imbalanced source domain (default: unweighted).
    """
    logits = logits_mu + noise * torch.exp(0.5 * logits_logvar)  # (M, B, C)
    m = noise.shape[0]
    return F.cross_entropy(
        logits.reshape(-1, logits.shape[-1]), target.repeat(m), weight=class_weight
    )


def uncertainty_calibration(
    logits_mu: Tensor, logits_logvar: Tensor, target: Tensor, margin: float, u_min: float
) -> Tensor:
    """Ranking and collapse hinges on predictive uncertainty, L_unc (App. C.2).

    .. math::
        L_{unc} = \\max(0, u_{cor} - u_{wro} + \\delta) + \\max(0, u_{min} - u_{wro})

    where :math:`u_{cor}`, :math:`u_{wro}` are the batch means of
    :math:`\\exp(\\tfrac{1}{2}\\log\\sigma^2)` (over classes too) on correctly and wrongly
    predicted samples (prediction = argmax of the mean logits). A batch without wrong
    predictions (or without correct ones) has nothing to rank, and the loss is 0 there.
    """
    u = predictive_uncertainty(logits_logvar)  # (B,)
    correct = logits_mu.argmax(dim=-1) == target
    if bool(correct.all()) or not bool(correct.any()):
        return u.sum() * 0.0
    u_cor, u_wro = u[correct].mean(), u[~correct].mean()
    return F.relu(u_cor - u_wro + margin) + F.relu(u_min - u_wro)


def prototype_diversity(C: Tensor) -> Tensor:
    """Orthogonality of the prototype dictionary, L_div = ||S - I||_F (App. C.3).

    :math:`S_{kl} = \\tilde{c}_k^\\top \\tilde{c}_l` with unit-normalised prototypes; ``C (K, R)``.
    """
    unit = F.normalize(C, dim=-1)
    S = unit @ unit.T  # (K, K)
    return torch.linalg.matrix_norm(S - torch.eye(C.shape[0], device=C.device), ord="fro")


def gaussian_kl_dims(mu: Tensor, logvar: Tensor, mask: Tensor) -> tuple[Tensor, Tensor]:
    """Per-dimension KL to N(0, 1) summed over ``mask``, ``(D,)``, and the posterior count.

    The pieces of free bits (Kingma et al., 2016): the batch-mean KL of each latent dimension is
    ``sums / count``; the objective floors each at lambda nats, :math:`\\sum_\\ell \\max(\\lambda,
    \\overline{\\mathrm{KL}}_\\ell)`, so a dimension below the floor gets no pull to the prior.
    """
    kl = 0.5 * (mu.pow(2) + logvar.exp() - logvar - 1.0)  # (..., D)
    weights = mask.to(kl.dtype).unsqueeze(-1)
    return (kl * weights).reshape(-1, kl.shape[-1]).sum(dim=0), weights.sum()


def gaussian_kl_sum(mu: Tensor, logvar: Tensor, mask: Tensor) -> tuple[Tensor, Tensor]:
    """Sum of per-posterior KLs over ``mask`` and their count (see :func:`gaussian_kl`)."""
    kl = 0.5 * (mu.pow(2) + logvar.exp() - logvar - 1.0).sum(dim=-1)  # (...)
    weights = mask.to(kl.dtype)
    return (kl * weights).sum(), weights.sum()


def gaussian_kl(mu: Tensor, logvar: Tensor, mask: Tensor) -> Tensor:
    """KL of diagonal Gaussians to N(0, I) (App. C.4), summed over latent dims.

    .. math::
        \\mathrm{KL} = \\frac{1}{2} \\sum_\\ell
        (\\mu_\\ell^2 + \\sigma_\\ell^2 - \\log\\sigma_\\ell^2 - 1)

    Reduction: mean over the posteriors selected by ``mask`` (``mu``/``logvar`` are
    ``(..., D)``, ``mask`` is ``(...)``). Decision: the paper sums over all posteriors; a sum
    grows with N^2 and the window, so the stated weight 1e-3 would mean something different
    for every scene size. A mean per posterior keeps lambda_KL scale-free.
    """
    total, count = gaussian_kl_sum(mu, logvar, mask)
    return total / count.clamp_min(1.0)
