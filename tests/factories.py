"""Test helpers shared by suites: the one factory of model configs, random feature frames and
module comparison."""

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


def random_frames(f: int, n: int) -> torch.Tensor:
    """Plausible features: boxes in [0, 1] with sizes, a one-hot category per row."""
    corners = torch.rand(f, n, 4)
    lo, hi = (
        torch.minimum(corners[..., :2], corners[..., 2:]),
        torch.maximum(corners[..., :2], corners[..., 2:]),
    )
    cats = torch.nn.functional.one_hot(torch.randint(0, 9, (f, n)), 9).float()
    return torch.cat([lo, hi, hi - lo, cats], dim=-1)
