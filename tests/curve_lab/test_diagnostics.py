"""The diagnostic sets isolate what they claim to, and ``curve diagnose`` fills a report."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from curve_core.checkpoint import load_checkpoint
from curve_core.config import CurveConfig
from curve_core.model.curve import CurveModel
from curve_lab.diagnose import diagnose_report
from curve_lab.diagnostics import build_diagnostic_sets, diagnose, source_conflicts
from curve_lab.experiments import ProtocolSizes, build_benchmark, source_test
from curve_lab.pipeline import EvaluateJob, evaluate
from curve_lab.train import TrainConfig, predict
from tests.factories import tiny_config

SIZES = ProtocolSizes(source=30, shifted=16, windows_per_episode=2)
CUE_TRACKS = range(10000, 20000)  # the generator's track ids of the persistent clutter


def _without_cue(frames: list) -> list:
    return [[d for d in f.detections if d.track_id not in CUE_TRACKS] for f in frames]


@pytest.mark.parametrize("protocol", ["windows", "paper"])
def test_cue_counterfactuals_differ_only_in_the_clutter(protocol: str) -> None:
    sizes = ProtocolSizes(source=40, shifted=8, windows_per_episode=2)
    always = source_test(protocol, sizes, 10, cue_p_risky=1.0, cue_p_safe=1.0)
    never = source_test(protocol, sizes, 10, cue_p_risky=0.0, cue_p_safe=0.0)
    assert [s.label for s in always] == [s.label for s in never]
    assert [s.meta["start"] for s in always] == [s.meta["start"] for s in never]
    assert all(s.meta["cue"] for s in always) and not any(s.meta["cue"] for s in never)
    clutter = 0
    for a, n in zip(always, never, strict=True):
        assert _without_cue(a.frames) == [f.detections for f in n.frames]
        clutter += sum(len(f.detections) for f in a.frames) - sum(
            len(f.detections) for f in n.frames
        )
        assert not any(d.track_id in CUE_TRACKS for f in n.frames for d in f.detections)
    assert clutter > 0


@pytest.mark.parametrize("protocol", ["windows", "paper"])
def test_source_test_without_overrides_is_the_benchmark_test_split(protocol: str) -> None:
    config = CurveConfig()
    bench = build_benchmark(protocol, config, SIZES)
    again = build_diagnostic_sets(protocol, config, SIZES)
    plain = source_test(protocol, SIZES, config.window)
    assert [s.label for s in plain] == bench.test.label.tolist()
    assert torch.equal(again.shift["shifted"].x, bench.shifted.x)
    # the counterfactual sets keep the test split's labels
    for data in (*again.cue.values(), again.shift["camera"], again.shift["weather"]):
        assert torch.equal(data.label, bench.test.label)


@pytest.mark.slow  # generates the shifted sets
def test_shifted_restriction_keeps_only_source_scenarios() -> None:
    from curve_lab.experiments import shifted_test

    shifted = shifted_test("windows", ProtocolSizes(shifted=40), 10)
    kept = [s for s in shifted if s.meta["scenario"] in source_conflicts()]
    assert 0 < len(kept) < len(shifted)  # the shift adds conflict types the source never has
    sets = build_diagnostic_sets("windows", CurveConfig(), ProtocolSizes(source=10, shifted=40))
    assert len(sets.shift["shifted_source_conflicts"]) == len(kept)


@pytest.mark.slow  # generates the counterfactual sets
def test_cue_logit_effect_is_the_paired_mean_difference() -> None:
    torch.manual_seed(0)
    model = CurveModel(tiny_config(window=10)).eval()
    sets = build_diagnostic_sets("windows", model.config, SIZES)
    figures = diagnose(model, sets)
    always, never = predict(model, sets.cue["cue_always"]), predict(model, sets.cue["cue_never"])
    assert always.logit is not None and never.logit is not None
    expected = float(np.mean(always.logit.astype(np.float64) - never.logit.astype(np.float64)))
    assert figures["cue_logit_effect"] == pytest.approx(expected)
    assert figures["cue_logit_effect"] != 0.0  # the clutter reaches an untrained model
    p = torch.sigmoid(torch.from_numpy(always.logit)).numpy()
    np.testing.assert_allclose(p, always.probability, rtol=1e-5, atol=1e-6)
    assert set(figures["shift"]) == {
        "camera", "weather", "cue_removed", "shifted_source_conflicts", "shifted"
    }  # fmt: skip


@pytest.mark.slow
def test_diagnose_fills_the_report_from_saved_models(tmp_path: Path) -> None:
    job = EvaluateJob(
        out=tmp_path,
        protocol="windows",
        seeds=(0,),
        variants=("curve", "dense_gcn"),
        sizes=SIZES,
        train=TrainConfig(epochs=1, batch_size=16),
        noise=False,
        adaptation=False,
    )
    evaluate(job)
    models = sorted((tmp_path / "models").glob("*.json"))
    assert [m.name for m in models] == ["curve-seed0.json", "dense_gcn-seed0.json"]
    saved = load_checkpoint(models[0])
    assert {"health", "history", "provenance"} <= set(saved.meta)
    diagnose_report(tmp_path / "evaluation.json", models)
    data = json.loads((tmp_path / "evaluation.json").read_text())
    for run in data["runs"]:
        assert set(run["diagnostics"]) >= {"cue", "cue_logit_effect", "shift"}
        assert run["health"]["jaccard"] == pytest.approx(1.0)
    effect = data["summary"]["curve"]["diagnostics"]["cue_logit_effect"]
    assert effect["n"] == 1 and np.isfinite(effect["mean"])
    markdown = (tmp_path / "evaluation.md").read_text()
    for heading in ("## Cue counterfactuals", "## The shift decomposed", "## Budgets"):
        assert heading in markdown
