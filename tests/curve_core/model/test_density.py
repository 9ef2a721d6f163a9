"""The shift density and the calibrated probability of the model's temporal step."""

from __future__ import annotations

import torch

from curve_core.config import CurveConfig
from curve_core.model.curve import CurveModel
from curve_core.model.density import EmbeddingDensity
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
    density = EmbeddingDensity(dim)
    density.fit(train, labels)
    inside = _gaussian(2000, dim, 1)
    assert 0.8 < density.frame_distance(inside).mean() < 1.2
    outside = _gaussian(2000, dim, 2, offset=-4.0)
    assert density.frame_distance(outside).mean() > 5 * density.frame_distance(inside).mean()


def test_a_window_scores_the_mean_of_its_valid_frames() -> None:
    density = EmbeddingDensity(4)
    density.fit(_gaussian(500, 4, 3), torch.zeros(500, dtype=torch.long))
    frames = _gaussian(6, 4, 4).view(2, 3, 4)
    mask = torch.tensor([[True, True, False], [True, False, False]])
    per_frame = density.frame_distance(frames)
    expected = torch.stack([per_frame[0, :2].mean(), per_frame[1, 0]])
    assert torch.allclose(density(frames, mask), expected)


def test_the_fitted_density_travels_in_the_state_dict() -> None:
    model = CurveModel(tiny_config())
    model.density.fit(_gaussian(300, model.embedding_dim, 5), torch.zeros(300, dtype=torch.long))
    copy = CurveModel(tiny_config())
    copy.load_state_dict(model.state_dict())
    assert bool(copy.density.fitted) and torch.equal(
        copy.density.precision, model.density.precision
    )


def test_no_shift_score_before_the_density_is_fitted_or_without_one() -> None:
    embeddings, mask = torch.randn(2, 3, 12), torch.ones(2, 3, dtype=torch.bool)
    assert CurveModel(tiny_config()).eval().temporal(embeddings, mask).shift is None
    plain = CurveModel(tiny_config(shift_density=False)).eval()
    assert plain.density is None and plain.temporal(embeddings, mask).shift is None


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
    assert CurveConfig().shift_density and CurveConfig().config_version == 3
