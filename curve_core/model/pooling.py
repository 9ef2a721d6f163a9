"""Stage 7: SAGPool (ratio 0.5, RGCN scoring, tanh gate) and global mean readout."""

from __future__ import annotations

import torch
from torch import Tensor, nn

from curve_core.model.rgcn import RelationalGraphConv


def topk_nodes(score: Tensor, node_mask: Tensor, ratio: float) -> Tensor:
    """Keep the ``ceil(ratio * n)`` best-scoring real nodes of each frame (PyG's ``topk``).

    Shapes: ``score (F, N)``, ``node_mask (F, N)`` -> boolean ``(F, N)``.
    """
    k = torch.ceil(ratio * node_mask.sum(dim=-1, keepdim=True))  # (F, 1)
    masked = score.masked_fill(~node_mask, float("-inf"))
    order = masked.argsort(dim=-1, descending=True, stable=True)  # (F, N)
    rank = order.argsort(dim=-1)  # (F, N): position of each node in the ranking
    return (rank < k) & node_mask


class SAGPoolReadout(nn.Module):
    """Self-attention graph pooling followed by a global mean readout (Lee et al., 2019).

    .. math::
        y = \\mathrm{RGCN}_{score}(H, A), \\quad
        idx = \\mathrm{top}_{\\lceil rN \\rceil}(y), \\quad
        g = \\frac{1}{|idx|} \\sum_{i \\in idx} h_i \\tanh(y_i)

    where :math:`A` is the kept, weighted, typed adjacency and :math:`r` the pooling ratio.

    Args:
        channels (int): node embedding size.
        num_relations (int): edge types of the scoring RGCN.
        ratio (float): fraction of nodes kept (paper: 0.5).

    Shapes:
        - input: ``h (F, N, C)``, ``incoming (F, N, N * R)`` (see
          :func:`~curve_core.model.rgcn.incoming_matrix`), ``node_mask (F, N)``
        - output: ``g (F, C)``, kept nodes ``(F, N)`` boolean
    """

    def __init__(self, channels: int, num_relations: int, ratio: float) -> None:
        super().__init__()
        if not 0.0 < ratio <= 1.0:
            raise ValueError(f"ratio must be in (0, 1], got {ratio}")
        self.channels, self.ratio = channels, ratio
        self.score = RelationalGraphConv(channels, 1, num_relations)

    def forward(self, h: Tensor, incoming: Tensor, node_mask: Tensor) -> tuple[Tensor, Tensor]:
        y = self.score(h, incoming).squeeze(-1)  # (F, N)
        kept = topk_nodes(y, node_mask, self.ratio)  # (F, N)
        gated = h * torch.tanh(y).unsqueeze(-1) * kept.unsqueeze(-1)  # (F, N, C)
        g = gated.sum(dim=-2) / kept.sum(dim=-1, keepdim=True).clamp_min(1)  # (F, C)
        return g, kept

    def __repr__(self) -> str:
        return f"{self.__class__.__name__}({self.channels}, ratio={self.ratio})"


__all__ = ["SAGPoolReadout", "topk_nodes"]
