"""Shared fixtures: seeded RNGs and a tiny model factory."""

from __future__ import annotations

from collections.abc import Callable

import pytest
import torch

from curve_core.config import CurveConfig
from curve_core.model.curve import CurveModel


@pytest.fixture(autouse=True)
def _seed() -> None:
    torch.manual_seed(0)


def tiny_config(**overrides: object) -> CurveConfig:
    """A small CURVE config for fast tests (same structure as the default, narrower layers)."""
    base: dict[str, object] = dict(
        node_latent_dim=8,
        encoder_hidden=16,
        num_relations=4,
        num_prototypes=6,
        gate_hidden=4,
        attention_dim=4,
        score_hidden=8,
        gcn_hidden=12,
        temporal_in=10,
        lstm_hidden=6,
        head_hidden=8,
        window=5,
    )
    base.update(overrides)
    return CurveConfig(**base)  # type: ignore[arg-type]


@pytest.fixture
def make_config() -> Callable[..., CurveConfig]:
    """``make_config(**overrides)`` -> a tiny config."""
    return tiny_config


@pytest.fixture
def tiny_model() -> CurveModel:
    return CurveModel(tiny_config()).eval()
