"""The model runner's batched compute equals plain runs; input preparation clips and orders."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from curve_core.batching import pad_features
from curve_core.checkpoint import load_checkpoint
from curve_core.features import Detection, Frame, FrameBoxes, default_anchors
from curve_core.frame_json import frame_to_json
from curve_core.graph import EDGE_DTYPE, NO_TRACK, edge_blocks
from service.errors import InvalidInput
from service.inference.inputs import FrameLimits
from service.inference.runner import ModelRunner
from service.inference.worker import WorkerLimits
from service.records import History
from service.schemas.common import FrameIn
from service.settings import Settings
from tests.edges import frame_edges
from tests.service.helpers import WINDOW, model_outputs, random_sequence


@pytest.fixture(scope="module")
def runner(checkpoint_path) -> ModelRunner:
    return ModelRunner(load_checkpoint(checkpoint_path))


@pytest.fixture(scope="module")
def limits(runner: ModelRunner) -> FrameLimits:
    return FrameLimits(bbox_tolerance=0.02, anchors=runner.config.anchors)


def features(limits: FrameLimits, frames: list[Frame]) -> list[np.ndarray]:
    return [limits.prepare(FrameBoxes.from_frame(f)).features for f in frames]


def test_a_batch_of_jobs_equals_each_job_alone(runner: ModelRunner, limits: FrameLimits) -> None:
    jobs = [
        (features(limits, random_sequence(seed, n)), History.empty())
        for seed, n in ((1, 1), (2, WINDOW), (3, 2))
    ]
    together = runner.compute(jobs)
    for job, batched in zip(jobs, together, strict=True):
        (alone,) = runner.compute([job])
        assert batched.probability == pytest.approx(alone.probability, abs=1e-6)
        assert batched.uncertainty == pytest.approx(alone.uncertainty, abs=1e-6)
        np.testing.assert_allclose(batched.embeddings, alone.embeddings, atol=1e-6)
        for got, want in zip(batched.edges, alone.edges, strict=True):
            for name in ("source", "target", "type"):  # same edges and types
                np.testing.assert_array_equal(got[name], want[name])
            for name in ("score", "sigma", "weight"):
                np.testing.assert_allclose(got[name], want[name], atol=1e-5)


def test_cached_history_equals_encoding_the_whole_window(
    runner: ModelRunner, limits: FrameLimits
) -> None:
    frames = random_sequence(4, WINDOW + 2)  # longer than T: the oldest frames fall out
    feats = features(limits, frames)
    (full,) = runner.compute([(feats, History.empty())])
    cached = History(full.embeddings[:-1], full.frame_shifts[:-1])
    (last,) = runner.compute([(feats[-1:], cached)])
    assert last.probability == pytest.approx(full.probability, abs=1e-6)
    assert last.uncertainty == pytest.approx(full.uncertainty, abs=1e-6)
    if full.shift_score is not None:
        assert last.shift_score == pytest.approx(full.shift_score, rel=1e-6)
    uncertainty, probability = model_outputs(runner.model, [frames[-WINDOW:]])
    assert full.probability == pytest.approx(float(probability[0]), abs=1e-5)
    assert full.uncertainty == pytest.approx(float(uncertainty[0]), abs=1e-5)


def test_prepare_clips_boxes_and_puts_anchors_first(limits: FrameLimits) -> None:
    frame = Frame(200, 100, [Detection("ped", (-2.0, 10.0, 203.0, 101.0), track_id=3)])
    prepared = limits.prepare(FrameBoxes.from_frame(frame))
    anchors = limits.anchors
    assert prepared.features.shape == (len(anchors) + 1, 15)
    assert prepared.nodes["anchor"].tolist() == [True] * len(anchors) + [False]
    assert prepared.nodes["bbox"][-1].tolist() == [0.0, 10.0, 200.0, 100.0]
    assert prepared.nodes["track_id"].tolist() == [NO_TRACK] * len(anchors) + [3]
    np.testing.assert_allclose(prepared.features[-1, :4], [0.0, 0.1, 1.0, 1.0])
    with pytest.raises(InvalidInput, match="outside"):
        outside = Frame(200, 100, [Detection("ped", (0.0, 0.0, 205.0, 10.0))])
        limits.prepare(FrameBoxes.from_frame(outside))


def test_edge_blocks_equal_the_models_edge_list(runner: ModelRunner, limits: FrameLimits) -> None:
    """The columnar blocks hold exactly the edges ``tests.edges.frame_edges`` lists, per frame."""
    x, mask = pad_features(features(limits, random_sequence(5, 3)))
    encoding = runner.model.encode_frames(x, mask)
    blocks = edge_blocks(encoding)
    assert len(blocks) == 3 and all(b.dtype == EDGE_DTYPE for b in blocks)
    for k, block in enumerate(blocks):
        listed = frame_edges(encoding, k)
        assert [tuple(r[:3]) for r in block.tolist()] == [
            (e.source, e.target, e.type) for e in listed
        ]
        for name in ("score", "sigma", "weight"):
            np.testing.assert_allclose(block[name], [getattr(e, name) for e in listed], rtol=1e-6)


def test_a_frame_prepared_from_the_body_equals_one_prepared_from_the_cores_frame(
    limits: FrameLimits,
) -> None:
    """The routes' path (the body's columns, ``FrameIn.to_boxes``) and the core's own columns of
    a ``Frame`` (``FrameBoxes.from_frame``, what the lab and clients build) give the same
    features and nodes, clipping included."""
    sticking_out = Frame(
        200,
        100,
        [Detection("ped", (-2.0, 10.0, 203.0, 101.0), 3), Detection("car", (5, 5, 20, 20))],
    )
    for frames in [[sticking_out], *(random_sequence(seed, 3, max_det=8) for seed in range(5))]:
        for frame in frames:
            body = FrameIn.model_validate_json(json.dumps(frame_to_json(frame)))
            columns = limits.prepare(body.to_boxes())
            objects = limits.prepare(FrameBoxes.from_frame(frame))
            np.testing.assert_array_equal(columns.features, objects.features)
            assert columns.nodes.tobytes() == objects.nodes.tobytes()
            assert (columns.frame_index, columns.timestamp) == (frame.frame_index, frame.timestamp)


def test_the_worker_and_frame_limits_take_the_settings_of_their_names() -> None:
    changed = {"queue_max_size": 3, "batch_max_size": 2, "batch_max_wait_ms": 4.5,
               "retry_after_s": 7, "torch_threads": 2}  # fmt: skip
    assert set(changed) == {f.name for f in dataclasses.fields(WorkerLimits)}  # every knob
    settings = Settings(**changed, bbox_tolerance=0.05)
    assert WorkerLimits.from_settings(settings) == WorkerLimits(**changed) != WorkerLimits()
    anchors = default_anchors()
    assert FrameLimits.from_settings(settings, anchors) == FrameLimits(0.05, anchors)
