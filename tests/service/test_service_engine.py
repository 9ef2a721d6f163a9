"""The engine's batched compute: cross-job batches and cached history equal plain runs."""

from __future__ import annotations

import numpy as np
import pytest
from service_helpers import WINDOW, model_outputs, random_sequence

from curve_core.checkpoint import load_checkpoint
from curve_core.features import Detection, Frame
from service.engine import Engine
from service.errors import InvalidInput
from service.metrics import ServiceMetrics


@pytest.fixture(scope="module")
def engine(checkpoint_path) -> Engine:
    from service.settings import Settings

    settings = Settings(checkpoint=checkpoint_path, max_detections=8)
    return Engine(load_checkpoint(checkpoint_path), settings, ServiceMetrics())


def features(engine: Engine, frames: list[Frame]) -> list[np.ndarray]:
    return [engine.prepare(f).features for f in frames]


def test_a_batch_of_jobs_equals_each_job_alone(engine: Engine) -> None:
    jobs = [
        (features(engine, random_sequence(seed, n)), np.zeros((0, 0)))
        for seed, n in ((1, 1), (2, WINDOW), (3, 2))
    ]
    together = engine.compute(jobs)
    for job, batched in zip(jobs, together, strict=True):
        (alone,) = engine.compute([job])
        assert batched.probability == pytest.approx(alone.probability, abs=1e-6)
        assert batched.uncertainty == pytest.approx(alone.uncertainty, abs=1e-6)
        np.testing.assert_allclose(batched.embeddings, alone.embeddings, atol=1e-6)
        for got, want in zip(batched.edges, alone.edges, strict=True):
            assert [e[:3] for e in got] == [e[:3] for e in want]  # same edges and types
            np.testing.assert_allclose([e[3:] for e in got], [e[3:] for e in want], atol=1e-5)


def test_cached_history_equals_encoding_the_whole_window(engine: Engine) -> None:
    frames = random_sequence(4, WINDOW + 2)  # longer than T: the oldest frames fall out
    feats = features(engine, frames)
    (full,) = engine.compute([(feats, np.zeros((0, 0)))])
    (last,) = engine.compute([(feats[-1:], full.embeddings[:-1])])
    assert last.probability == pytest.approx(full.probability, abs=1e-6)
    assert last.uncertainty == pytest.approx(full.uncertainty, abs=1e-6)
    uncertainty, probability = model_outputs(engine.model, [frames[-WINDOW:]])
    assert full.probability == pytest.approx(float(probability[0]), abs=1e-5)
    assert full.uncertainty == pytest.approx(float(uncertainty[0]), abs=1e-5)


def test_prepare_clips_boxes_and_puts_anchors_first(engine: Engine) -> None:
    frame = Frame(200, 100, [Detection("ped", (-2.0, 10.0, 203.0, 101.0), track_id=3)])
    prepared = engine.prepare(frame)
    anchors = engine.config.anchors
    assert prepared.features.shape == (len(anchors) + 1, 15)
    assert [n.anchor for n in prepared.nodes] == [True] * len(anchors) + [False]
    assert prepared.nodes[-1].bbox == (0.0, 10.0, 200.0, 100.0)
    np.testing.assert_allclose(prepared.features[-1, :4], [0.0, 0.1, 1.0, 1.0])
    with pytest.raises(InvalidInput, match="outside"):
        engine.prepare(Frame(200, 100, [Detection("ped", (0.0, 0.0, 205.0, 10.0))]))
    with pytest.raises(InvalidInput, match="at most 8"):
        engine.prepare(Frame(200, 100, [Detection("car", (0.0, 0.0, 5.0, 5.0))] * 9))
