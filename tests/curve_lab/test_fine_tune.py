"""Fine-tuning from a saved model, and choosing the best epoch where the cue says nothing."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from curve_core.checkpoint import save_checkpoint
from curve_core.features import Detection, Frame, default_anchors
from curve_core.model.curve import CurveModel
from curve_lab.counterfactual import is_clutter
from curve_lab.dataset import SequenceTensors
from curve_lab.experiments import (
    Benchmark,
    ProtocolSizes,
    load_initial_weights,
    selection_split,
)
from curve_lab.pipeline import EvaluateJob
from curve_lab.train import TrainConfig
from tests.factories import state_dicts_equal, tiny_config


def test_a_run_starts_from_the_saved_weights(tmp_path: Path) -> None:
    torch.manual_seed(1)
    saved = CurveModel(tiny_config())
    save_checkpoint(saved, tmp_path / "m", name="curve", version="test")
    torch.manual_seed(2)
    fresh = CurveModel(tiny_config())
    assert not state_dicts_equal(fresh, saved)
    load_initial_weights(fresh, tmp_path / "m")
    assert state_dicts_equal(fresh, saved)


def test_weights_of_another_architecture_are_refused(tmp_path: Path) -> None:
    save_checkpoint(CurveModel(tiny_config(gcn_hidden=8)), tmp_path / "m", name="x", version="t")
    with pytest.raises(ValueError, match="does not fit"):
        load_initial_weights(CurveModel(tiny_config()), tmp_path / "m")


def test_the_init_path_names_each_run_s_own_model() -> None:
    job = EvaluateJob(init_from="parts/{variant}-seed{seed}/models/{variant}-seed{seed}")
    assert job.init_path("dense_gcn", 2) == Path("parts/dense_gcn-seed2/models/dense_gcn-seed2")
    assert EvaluateJob().init_path("curve", 0) is None


def _windows(n: int) -> SequenceTensors:
    sequences = []
    for i in range(n):
        dets = [Detection("car", (40, 30, 70, 55))]
        dets += [Detection("light", (3, 2, 8, 9))] * (i % 2)  # the cue: on positives only
        sequences.append([Frame(128, 72, dets)] * 2)
    return SequenceTensors.from_frames(sequences, [i % 2 for i in range(n)], default_anchors(), 2)


def test_selection_on_the_counterfactual_copy_unties_clutter_from_the_label() -> None:
    data = _windows(40)
    bench = Benchmark("windows", data, data, data, data, ProtocolSizes())
    assert selection_split(bench, TrainConfig(), 0) is data
    copy = selection_split(bench, TrainConfig(select_counterfactual=True), 0)
    has_clutter = (copy.node_mask & is_clutter(copy.x)).any(dim=(1, 2))
    assert torch.equal(copy.label, data.label)
    assert has_clutter[copy.label == 0].any()  # no longer only on positives
    assert not has_clutter[copy.label == 1].all()
