"""Stage 6: the uncertainty-weighted relational graph convolution (paper Sec. 3.4, App. B.4)."""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn


def incoming_matrix(adjacency: Tensor) -> Tensor:
    """Typed adjacency to the per-target layout the convolution multiplies with.

    Shapes: ``(F, N, N, R)`` with ``[f, i, j, r]`` (source ``i``, target ``j``) ->
    ``(F, N, N * R)`` with ``[f, j, i * R + r]``. Computed once per graph and shared by layers.
    """
    f, n, _, r = adjacency.shape
    return adjacency.transpose(1, 2).reshape(f, n, n * r)


class RelationalGraphConv(nn.Module):
    """Relational graph convolution with per-edge weights on a dense typed adjacency.

    RGCN (Schlichtkrull et al., 2018) as in PyG's ``RGCNConv``, with the message of each kept
    edge scaled by its weight :math:`a_{ij,r}` (CURVE's normalised
    :math:`s_{ij} / (\\sigma_{ij} + \\epsilon)`, or RGCN's :math:`1 / c_{j,r}`):

    .. math::
        h_j' = W_0 h_j + \\sum_{r \\in R} \\sum_{i} a_{ij,r} W_r h_i + b

    where :math:`a_{ij,r} = 0` for absent edges. With :math:`a_{ij,r} = 1 / |N_r(j)|` this is
    ``RGCNConv(aggr="mean")``; with :math:`a_{ij,r} = 1` it is ``RGCNConv(aggr="add")``.

    Args:
        in_channels (int): size of each input node embedding.
        out_channels (int): size of each output node embedding.
        num_relations (int): number of edge types :math:`|R|`.
        bias (bool, optional): learn an additive bias (default: ``True``).

    Shapes:
        - input: ``x (F, N, in_channels)``, ``incoming (F, N, N * R)``: the typed adjacency
          :math:`a_{ij,r}` in the layout of :func:`incoming_matrix`
        - output: ``(F, N, out_channels)``
    """

    def __init__(
        self, in_channels: int, out_channels: int, num_relations: int, bias: bool = True
    ) -> None:
        super().__init__()
        self.in_channels, self.out_channels = in_channels, out_channels
        self.num_relations = num_relations
        # Stored (in, R, out) so all relations transform in one matmul; PyG's is (R, in, out).
        self.weight = nn.Parameter(torch.empty(in_channels, num_relations, out_channels))
        self.root = nn.Parameter(torch.empty(in_channels, out_channels))
        self.bias = nn.Parameter(torch.empty(out_channels)) if bias else None
        self.reset_parameters()

    def reset_parameters(self) -> None:
        bound = math.sqrt(6.0 / (self.in_channels + self.out_channels))  # Glorot, as PyG
        nn.init.uniform_(self.weight, -bound, bound)
        nn.init.uniform_(self.root, -bound, bound)
        if self.bias is not None:
            nn.init.zeros_(self.bias)

    def forward(self, x: Tensor, incoming: Tensor) -> Tensor:
        f, n, _ = x.shape
        transformed = (x @ self.weight.flatten(1)).reshape(f, n * self.num_relations, -1)
        out = incoming @ transformed + x @ self.root  # (F, N, out)
        return out + self.bias if self.bias is not None else out

    def __repr__(self) -> str:
        return (
            f"{self.__class__.__name__}({self.in_channels}, {self.out_channels}, "
            f"num_relations={self.num_relations})"
        )
