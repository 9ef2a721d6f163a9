"""Stage 5: relation scoring, Top-K ∪ threshold pruning and kept-edge weights (App. B.4)."""

from __future__ import annotations

import torch
from torch import Tensor, nn


class EdgeScorer(nn.Module):
    """Relation confidence :math:`s_{ij} = f_{score}(\\tilde{\\mu}_{ij}) \\in (0, 1)` (App. B.4).

    :math:`f_{score}` is a two-layer MLP with a sigmoid output, so the global threshold
    :math:`\\tau` and RS2G's confidence thresholds (0.25, 0.6) live on one scale.

    Args:
        num_relations (int): :math:`|R|`, size of the input embedding.
        hidden (int): hidden width.

    Shapes:
        - input: ``(..., R)``
        - output: ``(...)``
    """

    def __init__(self, num_relations: int, hidden: int) -> None:
        super().__init__()
        self.num_relations, self.hidden = num_relations, hidden
        self.net = nn.Sequential(nn.Linear(num_relations, hidden), nn.ReLU(), nn.Linear(hidden, 1))

    def forward(self, mu_tilde: Tensor) -> Tensor:
        return torch.sigmoid(self.net(mu_tilde)).squeeze(-1)

    def __repr__(self) -> str:
        return f"{self.__class__.__name__}({self.num_relations}, hidden={self.hidden})"


def pair_mask(node_mask: Tensor) -> Tensor:
    """Ordered pairs of real nodes without self pairs: ``(F, N) -> (F, N, N)``."""
    n = node_mask.shape[-1]
    eye = torch.eye(n, dtype=torch.bool, device=node_mask.device)
    return node_mask.unsqueeze(-1) & node_mask.unsqueeze(-2) & ~eye  # (F, N, N)


def prune_topk_threshold(
    score: Tensor, pairs: Tensor, k: int, tau: float, group: str = "source"
) -> Tensor:
    """The sparse edge set of App. B.4: each group's Top-K edges, union every edge above tau.

    .. math::
        R_{sparse} = \\{(i, j) \\mid i \\in \\mathrm{TopK}(\\{s_{i'j}\\}_{i' \\ne j}, K)\\}
        \\cup \\{(i, j) \\mid s_{ij} > \\tau\\}

    for ``group="target"`` (each target ``j`` keeps its K best sources, so a node can lose every
    out-edge); for ``group="source"`` (curve-v1, the paper's formula read literally) each source
    ``i`` keeps its K best targets, :math:`j \\in \\mathrm{TopK}(\\{s_{ij}\\}_{j \\ne i}, K)`.

    Args:
        score (Tensor): :math:`s_{ij}`, ``(F, N, N)``, ``[f, i, j]`` from source ``i`` to ``j``.
        pairs (Tensor): boolean candidate pairs ``(F, N, N)`` (real nodes, no self pairs).
        k (int): per-group budget; a group with fewer candidates keeps them all.
        tau (float): global threshold.
        group (str, optional): ``"target"`` or ``"source"`` (default: ``"source"``).

    Returns:
        Boolean kept edges ``(F, N, N)``, always a subset of ``pairs``.
    """
    if group not in ("target", "source"):
        raise ValueError(f"group must be 'target' or 'source', got {group!r}")
    n = score.shape[-1]
    k = min(k, max(n - 1, 0))
    keep = pairs & (score > tau)
    if k > 0:
        dim = -2 if group == "target" else -1  # rank sources per target, or targets per source
        masked = score.masked_fill(~pairs, float("-inf"))
        top = masked.topk(k, dim=dim).indices  # (F, k, N) or (F, N, k)
        in_top = torch.zeros_like(pairs).scatter_(dim, top, True)  # (F, N, N)
        keep = keep | (in_top & pairs)
    return keep


def normalise_incoming(raw: Tensor, keep: Tensor) -> Tensor:
    """Per-target normalisation of kept-edge weights: sum over sources ``i`` of ``[f, i, j]`` is 1.

    Shapes: ``raw (F, N, N)``, ``keep (F, N, N)`` -> ``(F, N, N)``, zero off ``keep``.
    """
    kept = torch.where(keep, raw, 0.0)
    total = kept.sum(dim=-2, keepdim=True)  # (F, 1, N)
    return kept / total.clamp_min(torch.finfo(raw.dtype).tiny)


def edge_weights(
    score: Tensor, sigma: Tensor | None, keep: Tensor, mode: str, eps: float = 1e-3
) -> Tensor:
    """Kept-edge message weights (App. B.4, with the score; SPEC step 6).

    .. math::
        w_{ij} = s_{ij} \\, \\frac{\\tilde{w}_{ij}}{\\sum_{i' \\in N(j)} \\tilde{w}_{i'j}}
        \\;\\text{(score\\_scaled)}, \\qquad
        w_{ij} = \\frac{s_{ij} \\tilde{w}_{ij}}{\\sum_{i' \\in N(j)} s_{i'j} \\tilde{w}_{i'j}}
        \\;\\text{(normalised, curve-v1)}

    where :math:`\\tilde{w}_{ij} = 1 / (\\sigma_{ij} + \\epsilon)` (1 when ``sigma`` is ``None``,
    the ablation without uncertainty) and :math:`N(j)` are ``j``'s kept sources. Under
    ``normalised`` the weights are blind to the scale of :math:`s`, so nothing trains the
    scores against :math:`\\tau`.

    Shapes: ``score``, ``sigma``, ``keep`` ``(F, N, N)`` -> ``(F, N, N)``.
    """
    if mode == "score_scaled":
        inverse = torch.ones_like(score) if sigma is None else 1.0 / (sigma + eps)
        return score * normalise_incoming(inverse, keep)
    if mode == "normalised":
        return normalise_incoming(score if sigma is None else score / (sigma + eps), keep)
    raise ValueError(f"mode must be 'score_scaled' or 'normalised', got {mode!r}")


def mean_weights(relations: Tensor) -> Tensor:
    """RGCN's 1/c_{j,r} normalisation: each typed edge weighs 1 / (edges of its type into j).

    Shapes: ``relations (F, N, N, R)`` boolean -> ``(F, N, N, R)`` float.
    """
    rel = relations.float()
    count = rel.sum(dim=-3, keepdim=True)  # (F, 1, N, R)
    return rel / count.clamp_min(1.0)
