"""Test helpers shared by suites: the one factory of model configs, and module comparison."""

from __future__ import annotations

import torch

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


def state_dicts_equal(a: torch.nn.Module, b: torch.nn.Module) -> bool:
    """Bit-exact comparison of two modules' parameters and buffers."""
    sa, sb = a.state_dict(), b.state_dict()
    return sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)
