"""The one factory of model configs for tests: every suite builds its configs through it."""

from __future__ import annotations

from curve_core.config import CurveConfig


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
