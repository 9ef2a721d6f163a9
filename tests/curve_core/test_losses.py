"""Each loss term of App. C against a value computed by hand on tiny tensors."""

import math

import torch

from curve_core.losses import (
    aleatoric_cross_entropy,
    gaussian_kl,
    gaussian_kl_dims,
    prototype_diversity,
    uncertainty_calibration,
)
from curve_core.model.curve import CurveModel


def test_aleatoric_cross_entropy_hand_computed() -> None:
    mu = torch.tensor([[1.0, 0.0]])
    logvar = torch.tensor([[0.0, math.log(4.0)]])  # sigma = (1, 2)
    noise = torch.tensor([[[0.5, -1.0]], [[0.0, 1.0]]])  # M = 2 -> logits (1.5, -2), (1, 2)
    expected = (math.log(1 + math.exp(-3.5)) + math.log(1 + math.exp(1.0))) / 2
    got = aleatoric_cross_entropy(mu, logvar, torch.tensor([0]), noise)
    assert math.isclose(float(got), expected, rel_tol=1e-6)


def test_aleatoric_cross_entropy_without_noise_is_plain_cross_entropy() -> None:
    mu = torch.randn(5, 2)
    target = torch.tensor([0, 1, 1, 0, 1])
    got = aleatoric_cross_entropy(mu, torch.zeros(5, 2), target, torch.zeros(10, 5, 2))
    torch.testing.assert_close(got, torch.nn.functional.cross_entropy(mu, target))


def test_uncertainty_calibration_hand_computed() -> None:
    mu = torch.tensor([[2.0, 0.0], [0.0, 2.0], [2.0, 0.0]])
    target = torch.tensor([0, 0, 1])  # correct, wrong, wrong
    sigma = torch.tensor([0.6, 0.2, 0.4])
    logvar = (2 * sigma.log()).unsqueeze(-1).expand(3, 2)
    # u_cor = 0.6, u_wro = 0.3: rank = 0.6 - 0.3 + 0.1 = 0.4, collapse = 0.5 - 0.3 = 0.2
    got = uncertainty_calibration(mu, logvar, target, margin=0.1, u_min=0.5)
    assert math.isclose(float(got), 0.6, rel_tol=1e-5)


def test_uncertainty_calibration_zero_without_both_groups() -> None:
    mu = torch.tensor([[2.0, 0.0], [0.0, 2.0]])
    logvar = torch.zeros(2, 2, requires_grad=True)
    assert (
        float(uncertainty_calibration(mu, logvar, torch.tensor([0, 1]), 0.1, 0.5).detach()) == 0.0
    )
    assert (
        float(uncertainty_calibration(mu, logvar, torch.tensor([1, 0]), 0.1, 0.5).detach()) == 0.0
    )


def test_prototype_diversity_hand_computed() -> None:
    C = torch.tensor([[1.0, 0.0], [3.0, 0.0], [0.0, 2.0]])  # two parallel, one orthogonal
    assert math.isclose(float(prototype_diversity(C)), math.sqrt(2.0), rel_tol=1e-6)
    assert float(prototype_diversity(torch.eye(3) * 5)) == 0.0


def test_gaussian_kl_hand_computed_and_masked_mean() -> None:
    mu = torch.tensor([[1.0, 0.0], [9.0, 9.0]])
    logvar = torch.tensor([[0.0, math.log(2.0)], [5.0, 5.0]])
    expected = 0.5 * ((1 + 1 - 0 - 1) + (0 + 2 - math.log(2.0) - 1))
    got = gaussian_kl(mu, logvar, torch.tensor([True, False]))
    assert math.isclose(float(got), expected, rel_tol=1e-6)
    assert float(gaussian_kl(torch.zeros(3, 4), torch.zeros(3, 4), torch.ones(3).bool())) == 0.0


def test_total_loss_uses_the_papers_weights(make_config) -> None:
    config = make_config()
    assert (config.lambda_unc, config.lambda_div, config.lambda_kl) == (1.0, 1e-2, 1e-3)
    assert (config.mc_samples, config.unc_margin, config.unc_min, config.num_prototypes) == (
        10,
        0.1,
        0.5,
        6,
    )
    model = CurveModel(config).train()
    x = torch.rand(4, 3, 6, 15)
    _, loss = model(
        x, torch.ones(4, 3, 6).bool(), torch.ones(4, 3).bool(), torch.tensor([0, 1, 0, 1])
    )
    assert config.lambda_sparse == 1e-2  # ours, config version 2 (docs/model.md)
    expected = loss.pred + loss.unc + 1e-2 * loss.div + 1e-3 * loss.kl + 1e-2 * loss.sparse
    torch.testing.assert_close(loss.total, expected)
    assert float(loss.kl) > 0 and float(loss.div) > 0 and 0 < float(loss.sparse) < 1
    assert 0 < float(loss.kl_mu) <= float(loss.kl) + 1e-6


def test_curve_v1_loss_has_no_sparsity_term(make_config) -> None:
    from curve_core.config import LEGACY_V1

    model = CurveModel(make_config(**LEGACY_V1)).train()
    x = torch.rand(4, 3, 6, 15)
    _, loss = model(
        x, torch.ones(4, 3, 6).bool(), torch.ones(4, 3).bool(), torch.tensor([0, 1, 0, 1])
    )
    expected = loss.pred + loss.unc + 1e-2 * loss.div + 1e-3 * loss.kl
    torch.testing.assert_close(loss.total, expected)
    assert float(loss.sparse) == 0.0


def test_gaussian_kl_dims_hand_computed() -> None:
    mu = torch.tensor([[1.0, 0.0], [2.0, 0.0], [9.0, 9.0]])
    logvar = torch.zeros(3, 2)
    sums, count = gaussian_kl_dims(mu, logvar, torch.tensor([True, True, False]))
    torch.testing.assert_close(sums, torch.tensor([0.5 * (1 + 4), 0.0]))
    assert float(count) == 2.0


def test_free_bits_floor_each_dimension_and_report_the_plain_kl(make_config) -> None:
    plain = CurveModel(make_config()).train()
    floored = CurveModel(make_config(kl_free_bits=10.0)).train()
    floored.load_state_dict(plain.state_dict())
    x, masks = torch.rand(2, 3, 6, 15), (torch.ones(2, 3, 6).bool(), torch.ones(2, 3).bool())
    target = torch.tensor([0, 1])
    torch.manual_seed(3)
    _, a = plain(x, *masks, target)
    torch.manual_seed(3)
    _, b = floored(x, *masks, target)
    torch.testing.assert_close(a.kl, b.kl)  # the reported KL is the plain one
    # every dimension sits below the 10-nat floor: the objective's KL is the floor
    dims = make_config().node_latent_dim + make_config().num_relations
    floor_total = b.pred + b.unc + 1e-2 * b.div + 1e-3 * 10.0 * dims + 1e-2 * b.sparse
    torch.testing.assert_close(b.total, floor_total)


def test_class_weights_weight_the_cross_entropy_per_class() -> None:
    from curve_lab.train import balanced_weights

    w = balanced_weights(torch.tensor([0, 0, 0, 1]))
    torch.testing.assert_close(w, torch.tensor([4 / 6, 4 / 2]))
    torch.testing.assert_close(balanced_weights(torch.tensor([1, 1])), torch.tensor([1.0, 0.5]))
    mu, target = torch.tensor([[1.0, 0.0], [0.0, 1.0]]), torch.tensor([0, 0])
    weighted = aleatoric_cross_entropy(
        mu, torch.zeros(2, 2), target, torch.zeros(1, 2, 2), torch.tensor([2.0, 1.0])
    )
    torch.testing.assert_close(weighted, torch.nn.functional.cross_entropy(mu, target))
