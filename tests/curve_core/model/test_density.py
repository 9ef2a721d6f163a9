"""The shift density and the calibrated probability of the model's temporal step."""

from __future__ import annotations

import torch

from curve_core.config import CurveConfig
from curve_core.model.curve import CurveModel
from curve_core.model.density import FrameDensity, input_statistics, window_shift
from tests.factories import tiny_config


def _gaussian(n: int, dim: int, seed: int, offset: float = 0.0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    scale = torch.linspace(0.5, 2.0, dim)
    return torch.randn(n, dim, generator=g) * scale + offset


def test_training_like_embeddings_score_about_one_and_shifted_ones_higher() -> None:
    dim = 8
    train = _gaussian(4000, dim, 0)
    labels = (torch.arange(4000) % 2).long()
    train[labels == 1] += 3.0  # two classes, one shared covariance
    density = FrameDensity(dim)
    density.fit(train, labels)
    inside = _gaussian(2000, dim, 1)
    assert 0.8 < density(inside).mean() < 1.2
    outside = _gaussian(2000, dim, 2, offset=-4.0)
    assert density(outside).mean() > 5 * density(inside).mean()


def test_a_window_scores_the_mean_of_its_valid_frames() -> None:
    density = FrameDensity(4)
    density.fit(_gaussian(500, 4, 3), torch.zeros(500, dtype=torch.long))
    per_frame = density(_gaussian(6, 4, 4).view(2, 3, 4))  # (B, T)
    mask = torch.tensor([[True, True, False], [True, False, False]])
    expected = torch.stack([per_frame[0, :2].mean(), per_frame[1, 0]])
    assert torch.allclose(window_shift(per_frame, mask), expected)


def test_input_statistics_are_over_real_nodes_only() -> None:
    x = torch.tensor([[[1.0, 2.0], [3.0, 6.0], [99.0, -99.0]]])  # (1, 3, 2), the last padding
    stats = input_statistics(x, torch.tensor([[True, True, False]]))
    assert torch.allclose(stats, torch.tensor([[2.0, 4.0, 1.0, 2.0, 2.0]]))


def test_the_shift_score_of_a_window_is_the_mean_of_its_frames_distances() -> None:
    torch.manual_seed(0)
    for features in ("input_stats", "embedding"):
        model = CurveModel(tiny_config(shift_features=features)).eval()
        x, node_mask = torch.randn(2, 3, 5, 15), torch.ones(2, 3, 5, dtype=torch.bool)
        frame_mask = torch.tensor([[True, True, True], [True, True, False]])
        flat = model.encode_frames(x[frame_mask], node_mask[frame_mask])
        stats = input_statistics(x[frame_mask], node_mask[frame_mask])
        fit_on = flat.embedding if features == "embedding" else stats
        train = fit_on.repeat(20, 1) + torch.randn(100, fit_on.shape[1])
        model.density.fit(train, torch.zeros(100, dtype=torch.long))
        frames = model.encode_frames(x[frame_mask], node_mask[frame_mask])
        assert torch.allclose(frames.shift, model.density(fit_on))
        output, _ = model(x, node_mask, frame_mask)
        expected = torch.stack([frames.shift[:3].mean(), frames.shift[3:].mean()])
        torch.testing.assert_close(output.prediction.shift, expected)


def test_the_fitted_density_travels_in_the_state_dict() -> None:
    model = CurveModel(tiny_config())
    dim = model.density.means.shape[1]
    model.density.fit(_gaussian(300, dim, 5), torch.zeros(300, dtype=torch.long))
    copy = CurveModel(tiny_config())
    copy.load_state_dict(model.state_dict())
    assert bool(copy.density.fitted) and torch.equal(
        copy.density.precision, model.density.precision
    )


def test_no_shift_score_before_the_density_is_fitted_or_without_one() -> None:
    x, node_mask = torch.randn(2, 3, 4, 15), torch.ones(2, 3, 4, dtype=torch.bool)
    frame_mask = torch.ones(2, 3, dtype=torch.bool)
    for model in (CurveModel(tiny_config()), CurveModel(tiny_config(shift_density=False))):
        model.eval()
        assert model(x, node_mask, frame_mask)[0].prediction.shift is None
        assert model.encode_frames(x[0], node_mask[0]).shift is None


def test_calibration_maps_the_collision_logit_and_identity_is_the_softmax() -> None:
    model = CurveModel(tiny_config()).eval()
    embeddings, mask = torch.randn(5, 3, 12), torch.ones(5, 3, dtype=torch.bool)
    raw = model.temporal(embeddings, mask)
    assert torch.equal(raw.probability, torch.softmax(raw.logits_mu, -1)[:, 1])
    model.set_calibration(0.5, -2.0)
    calibrated = model.temporal(embeddings, mask)
    assert torch.allclose(calibrated.probability, torch.sigmoid(0.5 * raw.logit - 2.0))
    assert model.config.calibration_scale == 0.5 and model.config.calibration_bias == -2.0


def test_version_two_configs_have_no_density_and_the_identity_calibration() -> None:
    old = {k: v for k, v in CurveConfig().to_dict().items()
           if k not in ("shift_density", "calibration_scale", "calibration_bias")}  # fmt: skip
    config = CurveConfig.from_dict(old | {"config_version": 2})
    assert not config.shift_density
    assert (config.calibration_scale, config.calibration_bias) == (1.0, 0.0)
    assert CurveConfig().shift_density and CurveConfig().config_version == 4


def test_version_three_configs_keep_the_density_on_the_embedding() -> None:
    old = {k: v for k, v in CurveConfig().to_dict().items() if k != "shift_features"}
    assert CurveConfig.from_dict(old | {"config_version": 3}).shift_features == "embedding"
    assert CurveConfig.from_dict(old | {"config_version": 4}).shift_features == "input_stats"
