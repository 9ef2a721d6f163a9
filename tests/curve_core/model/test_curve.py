"""Behaviour of the composed model: padding, batching, incremental use, gradients, variants."""

from __future__ import annotations

import pytest
import torch

from curve_core.config import LEGACY_V1, CurveConfig
from curve_core.model.curve import CurveModel
from tests.edges import Edge, frame_edges
from tests.factories import random_frames, tiny_config

VARIANTS = [
    {},
    {"use_intervention": False},
    {"use_uncertainty": False},
    {"graph_builder": "dense"},
    {"graph_builder": "rs2g", "rs2g_threshold": 0.25},
    {"graph_builder": "rule"},
]
IDS = ["curve", "no_intervention", "no_uncertainty", "dense", "rs2g", "rule"]


def assert_same_edges(a: list[Edge], b: list[Edge]) -> None:
    assert [(e.source, e.target, e.type) for e in a] == [(e.source, e.target, e.type) for e in b]
    values = [v for e in a for v in (e.score, e.sigma, e.weight)]
    assert values == pytest.approx([v for e in b for v in (e.score, e.sigma, e.weight)], rel=1e-5)


def model_for(make_config, overrides: dict) -> CurveModel:
    return CurveModel(make_config(**overrides)).eval()


@pytest.mark.parametrize("overrides", VARIANTS, ids=IDS)
def test_padded_frame_gives_the_unpadded_result(make_config, overrides: dict) -> None:
    model = model_for(make_config, overrides)
    x = random_frames(1, 7)
    ref = model.encode_frames(x, torch.ones(1, 7, dtype=torch.bool))
    padded = torch.cat([x, random_frames(1, 5) * 3.0], dim=1)  # garbage in the padding
    mask = torch.zeros(1, 12, dtype=torch.bool)
    mask[:, :7] = True
    got = model.encode_frames(padded, mask)
    torch.testing.assert_close(got.embedding, ref.embedding, rtol=1e-5, atol=1e-6)
    assert_same_edges(frame_edges(got, 0), frame_edges(ref, 0))
    assert torch.equal(got.pooled[:, :7], ref.pooled) and not got.pooled[:, 7:].any()
    assert not got.relations[:, 7:].any() and not got.relations[:, :, 7:].any()


@pytest.mark.parametrize("overrides", VARIANTS, ids=IDS)
def test_frames_in_a_batch_equal_frames_alone(make_config, overrides: dict) -> None:
    model = model_for(make_config, overrides)
    sizes = [4, 9, 6]
    frames = [random_frames(1, n) for n in sizes]
    x = torch.zeros(3, 9, 15)
    mask = torch.zeros(3, 9, dtype=torch.bool)
    for i, (f, n) in enumerate(zip(frames, sizes, strict=True)):
        x[i, :n], mask[i, :n] = f[0], True
    batch = model.encode_frames(x, mask)
    for i, (f, n) in enumerate(zip(frames, sizes, strict=True)):
        alone = model.encode_frames(f, torch.ones(1, n, dtype=torch.bool))
        torch.testing.assert_close(batch.embedding[i], alone.embedding[0], rtol=1e-5, atol=1e-6)
        assert batch.num_edges()[i] == alone.num_edges()[0]


def test_padded_sequences_give_unpadded_predictions(make_config) -> None:
    model = model_for(make_config, {})
    t, n = model.config.window, 6
    x = random_frames(2 * t, n).reshape(2, t, n, 15)
    node_mask = torch.ones(2, t, n, dtype=torch.bool)
    frame_mask = torch.ones(2, t, dtype=torch.bool)
    frame_mask[1, 2:] = False
    out, loss = model(x, node_mask, frame_mask)
    assert loss is None
    short, _ = model(x[1:, :2], node_mask[1:, :2], frame_mask[1:, :2])
    torch.testing.assert_close(out.prediction.probability[1], short.prediction.probability[0])
    torch.testing.assert_close(out.prediction.uncertainty[1], short.prediction.uncertainty[0])
    full, _ = model(x[:1], node_mask[:1], frame_mask[:1])
    torch.testing.assert_close(out.prediction.probability[0], full.prediction.probability[0])


def test_frame_by_frame_encoding_equals_whole_sequence_forward(make_config) -> None:
    model = model_for(make_config, {})
    t = model.config.window
    sizes = [5, 8, 3, 8, 6][:t]
    frames = [random_frames(1, n) for n in sizes]
    embeddings = torch.cat(
        [
            model.encode_frames(f, torch.ones(1, f.shape[1], dtype=torch.bool)).embedding
            for f in frames
        ]
    ).unsqueeze(0)  # (1, T, D)
    incremental = model.temporal(embeddings, torch.ones(1, len(sizes), dtype=torch.bool))
    x = torch.zeros(1, len(sizes), 8, 15)
    node_mask = torch.zeros(1, len(sizes), 8, dtype=torch.bool)
    for i, f in enumerate(frames):
        x[0, i, : f.shape[1]], node_mask[0, i, : f.shape[1]] = f[0], True
    whole, _ = model(x, node_mask, torch.ones(1, len(sizes), dtype=torch.bool))
    torch.testing.assert_close(incremental.probability, whole.prediction.probability)
    torch.testing.assert_close(incremental.uncertainty, whole.prediction.uncertainty)
    torch.testing.assert_close(embeddings, whole.embeddings, rtol=1e-5, atol=1e-6)


def test_inference_is_deterministic_and_training_samples(make_config) -> None:
    model = model_for(make_config, {})
    x, mask = random_frames(2, 6), torch.ones(2, 6, dtype=torch.bool)
    a, b = model.encode_frames(x, mask), model.encode_frames(x, mask)
    assert torch.equal(a.embedding, b.embedding)
    model.train()
    c, d = model.encode_frames(x, mask), model.encode_frames(x, mask)
    assert not torch.equal(c.embedding, d.embedding)


LEGACY = {k: v for k, v in LEGACY_V1.items()}  # curve-v1's behaviour
TYPINGS = [{"edge_typing": t} for t in ("soft", "one", "argmax")]


@pytest.mark.parametrize(
    "overrides",
    [*VARIANTS, *({**LEGACY, **v} for v in VARIANTS), *TYPINGS, {"kl_free_bits": 0.05}],
    ids=[*IDS, *(f"v1-{i}" for i in IDS), "soft", "one", "argmax", "free-bits"],
)
def test_every_trainable_parameter_gets_gradient(make_config, overrides: dict) -> None:
    """The guard against RS2G's bugs: untrained convolutions and a gradient-free edge encoder.

    Checked on a second step: at initialisation every sigma_ij is exactly 1 (zero-initialised
    log-variance head), so the log-sigma gate's input weights see log 1 = 0 on the first step.
    """
    model = CurveModel(make_config(**overrides)).train()
    b, t, n = 8, 3, 9
    node_mask = torch.ones(b, t, n, dtype=torch.bool)
    node_mask[::2, :, 6:] = False
    target = torch.tensor([0, 1] * 4)
    optimiser = torch.optim.Adam(model.parameters(), lr=1e-2)
    for _ in range(2):
        x = random_frames(b * t, n).reshape(b, t, n, 15)
        optimiser.zero_grad()
        _, loss = model(x, node_mask, torch.ones(b, t, dtype=torch.bool), target)
        loss.total.backward()
        optimiser.step()
    silent = [
        name
        for name, p in model.named_parameters()
        if p.requires_grad and (p.grad is None or not p.grad.abs().sum() > 0)
    ]
    assert silent == []
    assert any(k.startswith("convs.1.") for k in model.state_dict())  # convs are saved


@pytest.mark.parametrize("version", [2, 1])
def test_outputs_are_typed_and_consistent(make_config, version: int) -> None:
    tiny_model = model_for(make_config, {} if version == 2 else LEGACY)
    x, mask = random_frames(3, 7), torch.ones(3, 7, dtype=torch.bool)
    enc = tiny_model.encode_frames(x, mask)
    assert enc.embedding.shape == (3, tiny_model.embedding_dim)
    assert len(frame_edges(enc, 1)) == int(enc.num_edges()[1])
    for e in frame_edges(enc, 1):
        assert e.source != e.target and 0 <= e.type < tiny_model.config.num_relations
        assert 0 < e.score < 1 and e.sigma > 0 and 0 < e.weight <= 1
    incoming = enc.weight[1].sum(dim=(0, 2))  # per target
    has_in = enc.relations[1].any(dim=(0, 2))
    if version == 1:  # normalised: every receiving node's weights sum to 1
        torch.testing.assert_close(incoming[has_in], torch.ones(int(has_in.sum())))
    else:  # score-scaled: a convex combination of the kept scores, so below the best one
        kept = enc.relations[1].any(dim=-1)
        best = torch.where(kept, enc.score[1], 0.0).max(dim=0).values  # (N,) per target
        assert (incoming[has_in] <= best[has_in] + 1e-6).all()
        assert (incoming[has_in] > 0).all()
    assert torch.equal(enc.pooled.sum(-1), torch.full((3,), 4))  # ceil(0.5 * 7)
    pred = tiny_model.temporal(torch.randn(2, 5, tiny_model.embedding_dim), torch.ones(2, 5).bool())
    assert ((pred.probability >= 0) & (pred.probability <= 1)).all()
    assert (pred.uncertainty > 0).all() and pred.logits_mu.shape == (2, 2)


@pytest.mark.parametrize(("group", "dim"), [("target", 0), ("source", 1)])
def test_curve_keeps_topk_per_group_and_all_pairs_when_k_is_large(
    make_config, group: str, dim: int
) -> None:
    x, mask = random_frames(1, 8), torch.ones(1, 8, dtype=torch.bool)
    sparse = model_for(make_config, {"top_k": 2, "tau": 1.0, "topk_group": group})
    kept = sparse.encode_frames(x, mask).relations[0].any(-1)  # (N, N)
    assert torch.equal(kept.sum(dim), torch.full((8,), 2))  # in-degree (target) / out-degree
    dense = model_for(make_config, {"top_k": 7, "topk_group": group}).encode_frames(x, mask)
    assert int(dense.num_edges()[0]) == 8 * 7


@pytest.mark.parametrize(
    "overrides", [{}, {"edge_typing": "one"}, {"use_intervention": False}, {"top_k": 8}]
)
def test_scores_and_kept_edges_are_identical_in_train_and_eval_mode(
    make_config, overrides: dict
) -> None:
    """Config v2 builds the graph from the posterior means in training too (no dropout here)."""
    model = CurveModel(make_config(dropout=0.0, **overrides))
    x, mask = random_frames(4, 9), torch.ones(4, 9, dtype=torch.bool)
    mask[1, 6:] = False
    train = model.train().encode_frames(x, mask)
    evaluation = model.eval().encode_frames(x, mask)
    assert torch.equal(train.score, evaluation.score)
    assert torch.equal(train.relations, evaluation.relations)
    assert torch.equal(train.weight, evaluation.weight)
    torch.testing.assert_close(train.embedding, evaluation.embedding)


def test_curve_v1_scored_sampled_relations_in_training(make_config) -> None:
    """The behaviour config v1 keeps for old checkpoints: the training graph is a sample."""
    model = CurveModel(make_config(dropout=0.0, **LEGACY))
    x, mask = random_frames(4, 9), torch.ones(4, 9, dtype=torch.bool)
    train = model.train().encode_frames(x, mask)
    evaluation = model.eval().encode_frames(x, mask)
    assert not torch.equal(train.score, evaluation.score)


def test_soft_types_spread_the_message_and_report_the_argmax(make_config) -> None:
    soft = model_for(make_config, {"edge_typing": "soft", "type_temperature": 0.5})
    hard = model_for(make_config, {"edge_typing": "argmax"})
    hard.load_state_dict(soft.state_dict())
    x, mask = random_frames(2, 7), torch.ones(2, 7, dtype=torch.bool)
    a, b = soft.encode_frames(x, mask), hard.encode_frames(x, mask)
    assert torch.equal(a.relations, b.relations)  # same kept edges, same reported types
    kept = a.relations.any(-1)
    assert ((a.weight > 0).sum(-1)[kept] == soft.config.num_relations).all()
    torch.testing.assert_close(a.weight.sum(-1), b.weight.sum(-1))  # same total per edge
    # An edge reports its argmax type and its whole message weight, whatever the typing.
    assert [(e.source, e.target, e.type) for e in frame_edges(a, 0)] == [
        (e.source, e.target, e.type) for e in frame_edges(b, 0)
    ]
    soft_weights = [e.weight for e in frame_edges(a, 0)]
    assert soft_weights == pytest.approx([e.weight for e in frame_edges(b, 0)], rel=1e-5)
    one = model_for(make_config, {"edge_typing": "one"})
    assert one.convs[0].num_relations == 1
    assert one.encode_frames(x, mask).relations.shape[-1] == 1


def test_ablations_and_baselines_have_their_structure(make_config) -> None:
    assert CurveModel(make_config(use_intervention=False)).intervention is None
    assert CurveModel(make_config(use_uncertainty=False)).gate is None
    for builder in ("dense", "rule"):
        assert CurveModel(make_config(graph_builder=builder)).relation_encoder is None
    x, mask = random_frames(1, 6), torch.ones(1, 6, dtype=torch.bool)
    no_unc = model_for(make_config, {"use_uncertainty": False}).encode_frames(x, mask)
    assert int(no_unc.num_edges()[0]) == 30
    assert (
        int(
            model_for(make_config, {"graph_builder": "dense"}).encode_frames(x, mask).num_edges()[0]
        )
        == 30
    )


def test_rs2g_threshold_only_changes_acceptance(make_config) -> None:
    low = CurveModel(make_config(graph_builder="rs2g", rs2g_threshold=0.25)).eval()
    high = CurveModel(make_config(graph_builder="rs2g", rs2g_threshold=0.6)).eval()
    high.load_state_dict(low.state_dict())
    x, mask = random_frames(4, 8), torch.ones(4, 8, dtype=torch.bool)
    a, b = low.encode_frames(x, mask), high.encode_frames(x, mask)
    assert (b.relations <= a.relations).all()
    kept = b.relations.any(-1)
    assert (b.score[kept] > 0.6).all() and (a.score[a.relations.any(-1)] > 0.25).all()


def test_default_config_is_the_papers() -> None:
    c = CurveConfig()
    assert (c.num_relations, c.num_prototypes, c.top_k, c.gcn_hidden, c.gcn_layers) == (
        12,
        32,
        3,
        64,
        2,
    )
    assert (c.pool_ratio, c.temporal_in, c.lstm_hidden, c.dropout, c.window) == (
        0.5,
        50,
        20,
        0.5,
        10,
    )


def test_a_node_pruning_cut_off_leaves_the_readout_under_readout_senders() -> None:
    torch.manual_seed(3)
    model = CurveModel(tiny_config(readout="senders")).eval()
    x, node_mask = random_frames(6, 9), torch.ones(6, 9, dtype=torch.bool)
    enc = model.encode_frames(x, node_mask)
    sends = enc.weight.abs().sum(dim=(2, 3)) > 0  # (F, N): sources of >= 1 kept edge
    silent = node_mask & ~sends
    assert silent.any(), "per-target Top-K should leave some node without out-edges"
    assert not (enc.pooled & silent).any()
    assert enc.pooled.any(dim=-1).all()
    everyone = CurveModel(tiny_config(readout="all")).eval()
    everyone.load_state_dict(model.state_dict())
    assert (everyone.encode_frames(x, node_mask).pooled & silent).any()
