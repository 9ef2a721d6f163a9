"""The training probe's what-if models do what `curve bench training-probe` says they do."""

import pytest
import torch

from curve_lab.bench.model_latency import frame
from curve_lab.bench.training_probe import WHAT_IFS, build_model, parse_overrides


def frames(n: int = 7) -> tuple[torch.Tensor, torch.Tensor]:
    """Three frames of ``n`` random boxes: ``(3, n, 15)`` and their mask."""
    torch.manual_seed(1)
    x, mask = zip(*(frame(n, anchors=0) for _ in range(3)), strict=True)
    return torch.cat(x), torch.cat(mask)


@pytest.mark.parametrize("version", [1, 2])
@pytest.mark.parametrize("what_if", WHAT_IFS)
def test_every_what_if_trains_a_step(what_if: str, version: int) -> None:
    torch.manual_seed(0)
    model = build_model("curve", what_if, version).train()
    x, mask = frames()
    _, loss = model(x[None], mask[None], torch.ones(1, 3, dtype=torch.bool), torch.tensor([1]))
    loss.total.backward()
    assert torch.isfinite(loss.total)


def test_one_type_keeps_the_edges_and_uses_type_zero() -> None:
    torch.manual_seed(0)
    base = build_model("curve", "none", 1).eval()
    one = build_model("curve", "one-type", 1).eval()
    one.load_state_dict(base.state_dict())
    x, mask = frames()
    a, b = base.encode_frames(x, mask), one.encode_frames(x, mask)
    assert torch.equal(a.relations.any(-1), b.relations.any(-1))
    assert not b.relations[..., 1:].any()


def test_straight_through_forward_equals_argmax_typing_and_soft_type_spreads_messages() -> None:
    torch.manual_seed(0)
    base = build_model("curve", "none", 1).eval()  # these what-ifs change curve-v1's typing
    x, mask = frames()
    reference = base.encode_frames(x, mask)
    for what_if in ("straight-through", "soft-type"):
        model = build_model("curve", what_if, 1).eval()
        model.load_state_dict(base.state_dict())
        enc = model.encode_frames(x, mask)
        assert torch.equal(enc.relations, reference.relations)  # reported types: argmax
        if what_if == "straight-through":
            torch.testing.assert_close(enc.weight, reference.weight)
            torch.testing.assert_close(enc.embedding, reference.embedding)
        else:
            kept = reference.relations.any(-1)
            assert ((enc.weight > 0).sum(-1)[kept] > 1).all()
            torch.testing.assert_close(enc.weight.sum(-1), reference.weight.sum(-1))


def test_overrides_are_typed_and_config_1_is_curve_v1() -> None:
    overrides = parse_overrides(["edge_typing=one", "kl_free_bits=0.05", "top_k=2"])
    assert overrides == {"edge_typing": "one", "kl_free_bits": 0.05, "top_k": 2}
    assert parse_overrides(["graph_from_means=false"]) == {"graph_from_means": False}
    with pytest.raises(SystemExit):
        parse_overrides(["colour=red"])
    model = build_model("curve", "none", 1, {"top_k": 2})
    assert model.config.config_version == 1 and model.config.topk_group == "source"
    assert model.config.top_k == 2
