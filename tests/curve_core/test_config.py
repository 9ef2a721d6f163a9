import json
from pathlib import Path

import pytest

from curve_core.config import LEGACY_V1, CurveConfig


def test_config_round_trips_through_json() -> None:
    config = CurveConfig(graph_builder="rs2g", rs2g_threshold=0.6, top_k=5)
    again = CurveConfig.from_dict(json.loads(json.dumps(config.to_dict())))
    assert again == config


@pytest.mark.parametrize(
    "overrides",
    [
        {"graph_builder": "gat"},
        {"pool_ratio": 0.0},
        {"top_k": 0},
        {"dropout": 1.0},
        {"graph_builder": "dense", "use_intervention": False},
        {"feature_dim": 16},
    ],
)
def test_invalid_configs_raise_before_building(overrides: dict) -> None:
    with pytest.raises(ValueError):
        CurveConfig(**overrides)


def test_unknown_field_is_rejected() -> None:
    data = CurveConfig().to_dict() | {"colour": "red"}
    with pytest.raises(ValueError, match="unknown CurveConfig fields"):
        CurveConfig.from_dict(data)


def test_a_config_without_version_loads_with_curve_v1_behaviour() -> None:
    """curve-v1's JSON predates the version-2 fields; they get their version-1 meaning."""
    old = {k: v for k, v in CurveConfig().to_dict().items() if k not in LEGACY_V1}
    config = CurveConfig.from_dict(old)
    for name, value in LEGACY_V1.items():
        assert getattr(config, name) == value
    assert config == CurveConfig.legacy()
    again = CurveConfig.from_dict(json.loads(json.dumps(config.to_dict())))
    assert again == config and again.config_version == 1


def test_shipped_checkpoint_config_is_version_1() -> None:
    document = json.loads((Path(__file__).parents[2] / "weights" / "curve-v1.json").read_text())
    config = CurveConfig.from_dict(document["config"])
    assert config.config_version == 1
    assert (config.topk_group, config.edge_typing, config.graph_from_means) == (
        "source",
        "argmax",
        False,
    )


def test_default_config_is_version_4() -> None:
    c = CurveConfig()
    assert c.config_version == 4 and c.shift_density and c.shift_features == "input_stats"
    assert (c.calibration_scale, c.calibration_bias) == (1.0, 0.0)
    assert (c.topk_group, c.tau_selection, c.edge_weight, c.graph_from_means) == (
        "target",
        "fixed",
        "score_scaled",
        True,
    )
    assert CurveConfig.from_dict(c.to_dict()) == c


@pytest.mark.parametrize(
    "overrides",
    [
        {"config_version": 5},
        {"config_version": 0},
        {"shift_features": "logits"},
        {"calibration_scale": 0.0},
        {"calibration_scale": float("nan")},
        {"calibration_bias": float("inf")},
        {"topk_group": "row"},
        {"edge_typing": "gumbel"},
        {"type_temperature": 0.0},
        {"prototype_init_std": 0.0},
        {"kl_free_bits": -0.1},
        {"edge_weight": "normalised"},  # conflicts with lambda_sparse > 0 and a fixed tau
        {"edge_weight": "normalised", "lambda_sparse": 0.0},  # still a fixed tau
    ],
)
def test_conflicting_or_invalid_options_raise(overrides: dict) -> None:
    with pytest.raises(ValueError):
        CurveConfig(**overrides)
