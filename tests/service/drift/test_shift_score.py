"""A checkpoint with post-hoc outputs: calibrated probability, shift score, uncertain rule, drift
on the shift score, through the ASGI app."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import torch
from fastapi.testclient import TestClient

from curve_core.checkpoint import load_checkpoint, save_checkpoint
from curve_core.model.curve import CurveModel
from curve_core.uncertain import UncertainRule
from curve_lab.dataset import SequenceTensors
from curve_lab.posthoc import frame_shift_features
from curve_lab.reference import replay_reference
from service.drift import DriftMonitor
from service.main import create_app
from service.metrics import ServiceMetrics
from service.settings import Settings
from tests.factories import tiny_config
from tests.service.helpers import SMALL, domain_windows, frame_json, reference_frames

URL = "/v1/sessions/{}/frames"


@pytest.fixture(scope="module")
def fitted_checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The service suite's small model with a fitted density, a calibration and a reference."""
    torch.manual_seed(7)
    model = CurveModel(tiny_config(**SMALL)).eval()
    windows = reference_frames(200)
    data = SequenceTensors.from_frames(
        windows, [0] * len(windows), model.config.anchors, model.config.window
    )
    model.density.fit(*frame_shift_features(model, data))
    model.set_calibration(0.7, -1.2)
    reference = replay_reference(model, windows, "test-source")
    path = tmp_path_factory.mktemp("weights") / "curve-fitted"
    save_checkpoint(
        model, path, name="curve-fitted", version="0.3.0", meta={"reference": reference}
    )
    return path


@pytest.fixture
def fitted_client(fitted_checkpoint: Path) -> Iterator[TestClient]:
    with TestClient(create_app(Settings(checkpoint=fitted_checkpoint))) as client:
        yield client


def test_frames_and_predict_return_the_models_calibrated_probability_and_shift_score(
    fitted_client: TestClient, fitted_checkpoint: Path
) -> None:
    loaded = load_checkpoint(fitted_checkpoint)
    rule = UncertainRule.from_reference(loaded.meta["reference"])
    frames = domain_windows("shifted", 5, 1)[0]
    for frame in frames:
        body = fitted_client.post(URL.format("s"), json=frame_json(frame)).json()
    window = SequenceTensors.from_frames([frames], [0], loaded.config.anchors, loaded.config.window)
    with torch.inference_mode():
        out, _ = loaded.model(window.x, window.node_mask, window.frame_mask)
    p, shift = float(out.prediction.probability[0]), float(out.prediction.shift[0])
    assert body["collision_probability"] == pytest.approx(p, abs=1e-5)
    assert body["shift_score"] == pytest.approx(shift, rel=1e-4)
    assert body["uncertain"] == rule.flags(p, body["uncertainty"], shift)
    z = float(out.prediction.logit[0])
    assert p == pytest.approx(1 / (1 + np.exp(-(0.7 * z - 1.2))), abs=1e-6)
    stateless = fitted_client.post(
        "/v1/predict", json={"frames": [frame_json(f) for f in frames]}
    ).json()
    assert stateless["shift_score"] == pytest.approx(shift, rel=1e-4)
    assert stateless["collision_probability"] == pytest.approx(p, abs=1e-5)


def test_a_checkpoint_without_a_density_answers_a_null_shift_score(client: TestClient) -> None:
    frame = reference_frames(1)[0][0]
    body = client.post(URL.format("plain"), json=frame_json(frame)).json()
    assert body["shift_score"] is None


def test_the_drift_monitor_watches_the_shift_score(fitted_checkpoint: Path) -> None:
    reference = load_checkpoint(fitted_checkpoint).meta["reference"]
    monitor = DriftMonitor.from_checkpoint(reference, ServiceMetrics(), Settings())
    assert monitor.signal == "shift"
    rng = np.random.default_rng(0)
    quantiles = np.asarray(reference["shift"]["quantiles"])
    source = np.interp(rng.random(600) * 100, np.arange(101), quantiles)
    for value in source:  # the reference's own distribution: no drift
        monitor.observe(uncertainty=99.0, probability=None, shift=float(value))
    monitor.refresh()
    assert not monitor.detected
    for value in source * 3:  # the same traffic three times as far from the training frames
        monitor.observe(uncertainty=0.0, probability=None, shift=float(value))
    monitor.refresh()
    assert monitor.detected
