import pytest
import torch

from curve_core.model.structure import (
    edge_weights,
    mean_weights,
    normalise_incoming,
    pair_mask,
    prune_topk_threshold,
)


def test_pair_mask_has_no_self_pairs_and_no_padding() -> None:
    pairs = pair_mask(torch.tensor([[True, True, True, False]]))
    expected = torch.tensor(
        [[0, 1, 1, 0], [1, 0, 1, 0], [1, 1, 0, 0], [0, 0, 0, 0]], dtype=torch.bool
    )
    assert torch.equal(pairs[0], expected)


def test_topk_union_threshold_hand_case() -> None:
    score = torch.tensor(
        [
            [0.0, 0.9, 0.2, 0.3],
            [0.1, 0.0, 0.4, 0.95],
            [0.5, 0.6, 0.0, 0.7],
            [0.2, 0.1, 0.3, 0.0],
        ]
    ).unsqueeze(0)
    keep = prune_topk_threshold(score, pair_mask(torch.ones(1, 4, dtype=torch.bool)), 1, 0.8)
    expected = torch.zeros(4, 4, dtype=torch.bool)
    for i, j in [(0, 1), (1, 3), (2, 3), (3, 2)]:  # each row's best
        expected[i, j] = True
    # 0.9 and 0.95 are above tau but already top-1; nothing else passes 0.8
    assert torch.equal(keep[0], expected)
    keep_low_tau = prune_topk_threshold(
        score, pair_mask(torch.ones(1, 4, dtype=torch.bool)), 1, 0.55
    )
    assert keep_low_tau[0, 2, 1] and keep_low_tau[0, 2, 3] and not keep_low_tau[0, 2, 0]


def test_self_scores_never_kept_even_if_highest() -> None:
    score = torch.eye(5).unsqueeze(0) * 10 + torch.rand(1, 5, 5)
    keep = prune_topk_threshold(score, pair_mask(torch.ones(1, 5, dtype=torch.bool)), 2, 2.0)
    assert not keep[0].diagonal().any()
    assert torch.equal(keep[0].sum(-1), torch.full((5,), 2))


def test_a_spurious_node_can_lose_all_its_out_edges_under_per_target_topk() -> None:
    """Node 0 (say a light/sign box) is every target's least relevant source."""
    n, k = 6, 3
    score = torch.rand(1, n, n) * 0.5 + 0.4  # (1, N, N), [f, i, j]: source i -> target j
    score[0, 0, :] = 0.01  # the spurious node's out-edges score lowest for every target
    pairs = pair_mask(torch.ones(1, n, dtype=torch.bool))
    per_target = prune_topk_threshold(score, pairs, k, tau=2.0, group="target")
    assert not per_target[0, 0].any()  # silenced: it sends no message at all
    assert torch.equal(per_target[0].sum(dim=0), torch.full((n,), k))  # K sources per target
    per_source = prune_topk_threshold(score, pairs, k, tau=2.0, group="source")
    assert int(per_source[0, 0].sum()) == k  # curve-v1: every node always sends K messages


def test_per_target_topk_hand_case_and_tau_union() -> None:
    score = torch.tensor(
        [
            [0.0, 0.9, 0.2, 0.3],
            [0.1, 0.0, 0.4, 0.95],
            [0.5, 0.6, 0.0, 0.7],
            [0.2, 0.1, 0.3, 0.0],
        ]
    ).unsqueeze(0)
    pairs = pair_mask(torch.ones(1, 4, dtype=torch.bool))
    keep = prune_topk_threshold(score, pairs, 1, 0.8, group="target")
    expected = torch.zeros(4, 4, dtype=torch.bool)
    for i, j in [(2, 0), (0, 1), (1, 2), (1, 3)]:  # each column's best source
        expected[i, j] = True
    assert torch.equal(keep[0], expected)  # 0.9 and 0.95 are above tau and already kept
    low = prune_topk_threshold(score, pairs, 1, 0.65, group="target")
    assert low[0, 2, 3] and not low[0, 2, 1]  # 0.7 > tau joins; 0.6 does not
    with pytest.raises(ValueError):
        prune_topk_threshold(score, pairs, 1, 0.5, group="row")


def test_score_scaled_weights_carry_the_score_and_normalised_ones_do_not() -> None:
    score = torch.rand(2, 5, 5) * 0.8 + 0.1
    sigma = torch.rand(2, 5, 5) + 0.5
    keep = pair_mask(torch.ones(2, 5, dtype=torch.bool))
    scaled = edge_weights(score, sigma, keep, "score_scaled")
    inverse = torch.where(keep, 1.0 / (sigma + 1e-3), 0.0)
    expected = score * inverse / inverse.sum(dim=1, keepdim=True)
    torch.testing.assert_close(scaled, torch.where(keep, expected, 0.0))
    torch.testing.assert_close(edge_weights(score * 0.5, sigma, keep, "score_scaled"), scaled * 0.5)
    normalised = edge_weights(score, sigma, keep, "normalised")
    torch.testing.assert_close(edge_weights(score * 0.5, sigma, keep, "normalised"), normalised)
    torch.testing.assert_close(normalised.sum(dim=1), torch.ones(2, 5))
    plain = edge_weights(score, None, keep, "score_scaled")  # no uncertainty: 1 / |N(j)|
    torch.testing.assert_close(plain, torch.where(keep, score / 4, 0.0))


@pytest.mark.parametrize("k", [3, 4, 10])
def test_k_at_least_n_minus_one_keeps_every_pair(k: int) -> None:
    mask = torch.tensor([[True, True, True, True, False, False]])
    pairs = pair_mask(mask)
    for group in ("source", "target"):
        keep = prune_topk_threshold(torch.rand(1, 6, 6), pairs, k, tau=2.0, group=group)
        assert torch.equal(keep, pairs)


def test_padding_never_selected_when_few_real_nodes() -> None:
    mask = torch.tensor([[True, True, False, False, False]])
    score = torch.rand(1, 5, 5)
    score[0, :, 2:] = 5.0  # padded targets look attractive
    score[0, 2:, :] = 5.0  # and so do padded sources
    for group in ("source", "target"):
        keep = prune_topk_threshold(score, pair_mask(mask), 3, 0.5, group=group)
        assert keep[0].nonzero().tolist() == [[0, 1], [1, 0]]


def test_normalise_incoming_sums_to_one_per_target() -> None:
    raw = torch.rand(2, 4, 4) + 0.1
    keep = pair_mask(torch.ones(2, 4, dtype=torch.bool))
    keep[0, :, 3] = False  # node 3 of frame 0 receives nothing
    w = normalise_incoming(raw, keep)
    sums = w.sum(dim=1)
    assert torch.allclose(sums[1], torch.ones(4))
    assert torch.allclose(sums[0, :3], torch.ones(3)) and sums[0, 3] == 0
    assert (w[~keep] == 0).all()


def test_mean_weights_are_one_over_typed_in_degree() -> None:
    rel = torch.zeros(1, 3, 3, 2, dtype=torch.bool)
    rel[0, 0, 2, 0] = rel[0, 1, 2, 0] = rel[0, 1, 2, 1] = True
    w = mean_weights(rel)
    assert w[0, 0, 2, 0] == 0.5 and w[0, 1, 2, 0] == 0.5 and w[0, 1, 2, 1] == 1.0
    assert w.sum() == 2.0
