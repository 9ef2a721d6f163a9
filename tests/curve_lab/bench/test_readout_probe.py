"""The readout what-ifs change only the readout, and only inside their block."""

from __future__ import annotations

import torch

from curve_core.features import CATEGORY_INDEX
from curve_core.model.curve import CurveModel
from curve_lab.bench.readout_probe import clutter_of, readout_rule, without_clutter
from tests.factories import tiny_config


def _frames() -> tuple[torch.Tensor, torch.Tensor]:
    torch.manual_seed(0)
    corners = torch.rand(4, 8, 4)
    lo, hi = (
        torch.minimum(corners[..., :2], corners[..., 2:]),
        torch.maximum(corners[..., :2], corners[..., 2:]),
    )
    cats = torch.randint(0, 9, (4, 8))
    cats[:, :2] = CATEGORY_INDEX["light"]  # two clutter nodes in every frame
    one_hot = torch.nn.functional.one_hot(cats, 9).float()
    return torch.cat([lo, hi, hi - lo, one_hot], dim=-1), torch.ones(4, 8, dtype=torch.bool)


def test_clutter_out_of_readout_leaves_the_graph_and_restores_the_model() -> None:
    model = CurveModel(tiny_config()).eval()
    x, mask = _frames()
    before = model.encode_frames(x, mask)
    assert (before.pooled & clutter_of(x)).any()
    with readout_rule(model, without_clutter):
        inside = model.encode_frames(x, mask)
    assert not (inside.pooled & clutter_of(x)).any()
    assert torch.equal(inside.weight, before.weight)  # same graph, same messages
    after = model.encode_frames(x, mask)
    assert torch.equal(after.pooled, before.pooled)
    assert torch.equal(after.embedding, before.embedding)
