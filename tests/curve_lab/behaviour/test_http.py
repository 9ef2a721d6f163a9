"""One family through the HTTP API: a session's last probability is the suite's window score."""

from __future__ import annotations

import os

import numpy as np
import pytest
from fastapi.testclient import TestClient

from curve_core.checkpoint import load_checkpoint
from curve_core.frame_json import frame_to_json
from curve_lab.behaviour.detector import render
from curve_lab.behaviour.edits import add_clutter
from curve_lab.behaviour.scenes import closing_lead
from curve_lab.behaviour.scorer import ModelScorer
from curve_lab.behaviour.suite import scene_rng
from service.main import create_app
from service.settings import Settings
from tests.curve_lab.behaviour.helpers import SHIPPED_CHECKPOINT


def test_served_probabilities_are_the_suites(monkeypatch: pytest.MonkeyPatch) -> None:
    for name in list(os.environ):
        if name.startswith("CURVE_"):
            monkeypatch.delenv(name)
    checkpoint = load_checkpoint(SHIPPED_CHECKPOINT)
    window = checkpoint.config.window
    windows = []
    for i in range(6):
        rng = scene_rng(0, "http/closing_lead", i)
        scene = closing_lead(rng, window)
        windows.append(render(add_clutter(scene, rng, i, presence=0.7) if i % 2 else scene))
    expected = ModelScorer(checkpoint.model)(windows)

    served = []
    # A generous deadline: on a loaded machine a frame's compute must not turn into a 503.
    settings = Settings(checkpoint=SHIPPED_CHECKPOINT, request_timeout_s=120.0)
    with TestClient(create_app(settings)) as client:
        for i, frames in enumerate(windows):
            for frame in frames:
                response = client.post(
                    f"/v1/sessions/behaviour-{i}/frames", json=frame_to_json(frame)
                )
                assert response.status_code == 200, response.text
            body = response.json()
            assert body["window"] == {"capacity": window, "frames": window, "complete": True}
            served.append(body["collision_probability"])
    np.testing.assert_allclose(served, expected, atol=1e-5, rtol=0)
    assert np.ptp(expected) > 1e-3  # the scenes differ, so agreement is not by accident
