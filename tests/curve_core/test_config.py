import json

import pytest

from curve_core.config import CurveConfig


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
