"""Service fixtures: a small seeded checkpoint with its own reference, settings and clients."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from fastapi.testclient import TestClient
from service_helpers import SMALL, FakeClock, model_outputs, reference_frames

from curve_core.checkpoint import save_checkpoint
from curve_core.config import CurveConfig
from curve_core.drift import summarise
from curve_core.model.curve import CurveModel
from service.main import create_app
from service.settings import Settings


@pytest.fixture(scope="session")
def checkpoint_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small seeded CURVE checkpoint whose reference is its own output on source windows."""
    torch.manual_seed(7)
    model = CurveModel(CurveConfig(**SMALL)).eval()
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


@pytest.fixture(autouse=True)
def _no_curve_env(monkeypatch: pytest.MonkeyPatch) -> None:
    """Settings in tests come from the test, never from the developer's CURVE_* variables."""
    import os

    for name in list(os.environ):
        if name.startswith("CURVE_"):
            monkeypatch.delenv(name)


@pytest.fixture
def clock() -> FakeClock:
    return FakeClock()


@pytest.fixture
def make_settings(checkpoint_path: Path) -> Callable[..., Settings]:
    def make(**overrides: Any) -> Settings:
        return Settings(checkpoint=checkpoint_path, **overrides)

    return make


@pytest.fixture
def make_client(
    make_settings: Callable[..., Settings], clock: FakeClock
) -> Iterator[Callable[..., TestClient]]:
    """``make_client(**settings)`` -> a started TestClient (its lifespan runs) on ``clock``."""
    clients: list[TestClient] = []

    def make(**overrides: Any) -> TestClient:
        client = TestClient(create_app(make_settings(**overrides), clock=clock))
        client.__enter__()
        clients.append(client)
        return client

    yield make
    for client in clients:
        client.__exit__(None, None, None)


@pytest.fixture
def client(make_client: Callable[..., TestClient]) -> TestClient:
    return make_client()
