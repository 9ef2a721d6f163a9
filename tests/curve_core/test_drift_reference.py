"""The replayed drift reference: the service's per-frame answers, and `curve reference`."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from curve_core.batching import sequences_to_tensors
from curve_core.checkpoint import load_checkpoint, read_checkpoint_json, save_checkpoint
from curve_core.cli import main
from curve_core.drift import summarise
from curve_core.features import frame_features
from curve_core.model.curve import CurveModel
from curve_lab.experiments import windows
from curve_lab.reference import (
    StreamOutputs,
    design_effect,
    replay_streams,
    sessions,
    validation_episodes,
)
from tests.service.helpers import random_sequence


@torch.no_grad()
def forward_on_prefixes(model: CurveModel, stream: list) -> np.ndarray:
    """``model.forward`` on the last ``min(k + 1, T)`` frames at every frame ``k``."""
    t = model.config.window
    prefixes = [stream[max(0, k - t + 1) : k + 1] for k in range(len(stream))]
    feats = [[frame_features(f, model.config.anchors) for f in w] for w in prefixes]
    out, _ = model(*sequences_to_tensors(feats, t))
    return out.prediction.uncertainty.numpy()


def test_replay_answers_every_frame_over_its_growing_then_sliding_window(tiny_model) -> None:
    t = tiny_model.config.window  # 5
    streams = [random_sequence(1, 2 * t + 3), random_sequence(2, 2), random_sequence(3, t)]
    out = replay_streams(tiny_model, streams)
    assert len(out) == sum(len(s) for s in streams)
    assert out.stream.tolist() == [0] * (2 * t + 3) + [1] * 2 + [2] * t
    assert out.position.tolist()[: 2 * t + 3] == list(range(2 * t + 3))
    expected = np.concatenate([forward_on_prefixes(tiny_model, s) for s in streams])
    np.testing.assert_allclose(out.uncertainty, expected, rtol=1e-5, atol=1e-6)
    assert np.all((out.probability >= 0) & (out.probability <= 1))


def test_replay_refuses_empty_streams(tiny_model) -> None:
    with pytest.raises(ValueError):
        replay_streams(tiny_model, [random_sequence(0, 3), []])


def outputs(values: list[float], stream: list[int]) -> StreamOutputs:
    v, s = np.asarray(values, dtype=np.float64), np.asarray(stream)
    return StreamOutputs(v, v, s, np.zeros_like(s))


def test_design_effect_is_one_for_independent_and_l_for_constant_sessions() -> None:
    rng = np.random.default_rng(0)
    independent = rng.normal(size=20_000)
    summary = summarise(independent)
    iid = design_effect(outputs(list(independent), list(np.arange(20_000) // 10)), summary)
    assert iid == pytest.approx(1.0, abs=0.25)
    # 2,000 sessions of 10 equal predictions each: each session is one value.
    constant = np.repeat(rng.normal(size=2_000), 10)
    summary = summarise(constant)
    same = design_effect(outputs(list(constant), list(np.arange(20_000) // 10)), summary)
    assert same == pytest.approx(10.0, rel=0.02)


def test_validation_episodes_are_the_benchmarks_and_sessions_start_at_their_start() -> None:
    episodes = validation_episodes(data_seed=0, episodes=3, window=10)
    sampled = windows("source", 3, 1, 10, 10)  # build_benchmark's validation split, seed 0
    for ep, win in zip(episodes, sampled, strict=True):
        start = win.meta["start"]
        assert ep.frames[start : start + len(win.frames)] == win.frames
    cut = sessions(episodes, 4)
    assert [len(s) for s in cut] == [4, 4, 4] and cut[0] == episodes[0].frames[:4]
    assert [len(s) for s in sessions(episodes, None)] == [len(e.frames) for e in episodes]
    with pytest.raises(ValueError):
        sessions(episodes, 0)


def test_curve_reference_rewrites_only_the_reference(tiny_model, tmp_path: Path) -> None:
    path = tmp_path / "tiny"
    save_checkpoint(tiny_model, path, name="tiny", version="0.0.1", meta={"metrics": {"a": 1}})
    before = read_checkpoint_json(path)
    assert main(["reference", str(path), "--episodes", "4", "--threads", "1"]) == 0
    after = read_checkpoint_json(path)
    assert {k: v for k, v in after.items() if k != "reference"} == {
        k: v for k, v in before.items() if k != "reference"
    }
    reference = after["reference"]
    window = load_checkpoint(path).config.window  # the sha256 still verifies
    assert reference["replay"] == {
        "sessions": 4,
        "window": window,
        "preset": "source",
        "data_seed": 0,
        "episodes": 4,
        "session_frames": window,
    }
    assert reference["n"] == 4 * window == reference["uncertainty"]["n"]
    assert reference["uncertainty"]["frames_per_sample"] >= 1.0
    assert 0 < reference["uncertainty_threshold"] <= reference["uncertainty"]["quantiles"][-1]
    json.dumps(reference)
