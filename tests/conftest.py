"""Shared fixtures: seeded RNGs, tiny models, and a small seeded checkpoint on disk."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest
import torch

from curve_core.checkpoint import save_checkpoint
from curve_core.config import CurveConfig
from curve_core.drift import summarise
from curve_core.model.curve import CurveModel
from tests.factories import tiny_config
from tests.redis_server import RedisServer, ensure_redis_server
from tests.service.helpers import SMALL, model_outputs, reference_frames


@pytest.fixture(autouse=True)
def _seed() -> None:
    torch.manual_seed(0)


@pytest.fixture
def anyio_backend() -> str:
    """``@pytest.mark.anyio`` tests run on asyncio (the service's loop) only."""
    return "asyncio"


@pytest.fixture
def make_config() -> Callable[..., CurveConfig]:
    """``make_config(**overrides)`` -> a tiny config."""
    return tiny_config


@pytest.fixture
def tiny_model() -> CurveModel:
    return CurveModel(tiny_config()).eval()


@pytest.fixture(scope="session")
def checkpoint_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small seeded CURVE checkpoint whose reference is its own output on source windows."""
    torch.manual_seed(7)
    model = CurveModel(tiny_config(**SMALL)).eval()
    uncertainty, probability = model_outputs(model, reference_frames(400))
    reference = {
        "n": len(uncertainty),
        "split": "test-source",
        "uncertainty": summarise(uncertainty),
        "collision_probability": summarise(probability),
        "uncertainty_threshold": float(np.quantile(uncertainty, 0.5)),
    }
    path = tmp_path_factory.mktemp("weights") / "curve-test"
    save_checkpoint(model, path, name="curve-test", version="0.1.0", meta={"reference": reference})
    return path


@pytest.fixture(scope="module")
def redis_server() -> Iterator[RedisServer]:
    """A running ``redis-server`` of the module's own (see :mod:`tests.redis_server`)."""
    server = RedisServer(ensure_redis_server())
    server.start()
    try:
        yield server
    finally:
        server.stop()
