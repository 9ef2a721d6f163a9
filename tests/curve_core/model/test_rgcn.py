"""Our dense RGCN layer against PyG's RGCNConv / FastRGCNConv on identical weights."""

import pytest
import torch
from torch_geometric.nn import FastRGCNConv, RGCNConv

from curve_core.model.rgcn import RelationalGraphConv, incoming_matrix
from curve_core.model.structure import mean_weights


def random_typed_graph(n: int, r: int, p: float = 0.4) -> torch.Tensor:
    """Boolean (1, N, N, R): each ordered pair gets each type with probability p, no self loops."""
    rel = torch.rand(1, n, n, r) < p
    rel[0, torch.arange(n), torch.arange(n)] = False
    return rel


def as_edge_list(rel: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    src, dst, typ = rel[0].nonzero().T
    return torch.stack([src, dst]), typ


def copy_weights(ours: RelationalGraphConv, theirs: torch.nn.Module) -> None:
    with torch.no_grad():
        ours.weight.copy_(theirs.weight.permute(1, 0, 2))  # (R, in, out) -> (in, R, out)
        ours.root.copy_(theirs.root)
        ours.bias.copy_(theirs.bias)


@pytest.mark.parametrize("pyg_layer", [RGCNConv, FastRGCNConv])
@pytest.mark.parametrize("aggr", ["mean", "add"])
@pytest.mark.parametrize(("n", "r"), [(7, 3), (12, 5), (5, 1)])
def test_matches_pyg(pyg_layer: type, aggr: str, n: int, r: int) -> None:
    theirs = pyg_layer(6, 4, r, aggr=aggr)
    ours = RelationalGraphConv(6, 4, r)
    copy_weights(ours, theirs)
    x = torch.randn(n, 6)
    rel = random_typed_graph(n, r)
    edge_index, edge_type = as_edge_list(rel)
    adjacency = mean_weights(rel) if aggr == "mean" else rel.float()
    expected = theirs(x, edge_index, edge_type)
    got = ours(x.unsqueeze(0), incoming_matrix(adjacency))[0]
    torch.testing.assert_close(got, expected, rtol=1e-5, atol=1e-5)


def test_edge_weights_scale_messages_like_a_reference_loop() -> None:
    layer = RelationalGraphConv(3, 2, 2)
    x = torch.randn(1, 4, 3)
    adjacency = torch.rand(1, 4, 4, 2) * random_typed_graph(4, 2, 0.5)
    expected = x[0] @ layer.root + layer.bias
    expected = expected.clone()
    for i in range(4):
        for j in range(4):
            for r in range(2):
                expected[j] += adjacency[0, i, j, r] * (x[0, i] @ layer.weight[:, r])
    torch.testing.assert_close(layer(x, incoming_matrix(adjacency))[0], expected)
