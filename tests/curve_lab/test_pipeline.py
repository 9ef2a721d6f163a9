"""The training pipeline end to end on tiny data, and the shipped checkpoint's recorded figure."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from curve_core.checkpoint import load_checkpoint
from curve_lab.evaluation import CI_CHECK_SET, ci_check
from curve_lab.experiments import ProtocolSizes
from curve_lab.pipeline import EvaluateJob, TrainJob, evaluate, merge_reports, train_shipped
from curve_lab.results import EvaluationReport
from curve_lab.train import TrainConfig

REPO = Path(__file__).resolve().parents[2]
SHIPPED = REPO / "weights" / "curve-v3"  # the served default
# v2 and v1 stay reproducible (v2 is also the paper's CURVE of the card's tables)
CHECKPOINTS = [SHIPPED, REPO / "weights" / "curve-v2", REPO / "weights" / "curve-v1"]


@pytest.mark.slow
def test_smoke_training_run_writes_a_complete_checkpoint(tmp_path: Path) -> None:
    job = TrainJob(
        out=tmp_path / "smoke",
        sizes=ProtocolSizes(source=30, shifted=10, windows_per_episode=2),
        train=TrainConfig(epochs=2, batch_size=16),
        dota=False,
    )
    meta = train_shipped(job)
    loaded = load_checkpoint(tmp_path / "smoke")
    for key in ("provenance", "metrics", "reference", "ci_check", "health"):
        assert key in loaded.meta
    for split in ("test", "shifted"):
        assert set(meta["metrics"][split]) >= {"acc", "auc", "mcc", "avg_degree", "avg_edges"}
    assert loaded.meta["provenance"]["epochs_run"] == 2
    assert loaded.meta["reference"]["uncertainty_threshold"] > 0
    assert {"kl_passes_epoch", "low_auc_epochs", "jaccard"} <= set(loaded.meta["health"])
    assert loaded.version.endswith("+local")  # not the shipped checkpoint
    assert loaded.meta["calibration"]["method"] in ("platt", "prior_offset")
    assert loaded.model.density is not None and bool(loaded.model.density.fitted)


@pytest.mark.parametrize("path", CHECKPOINTS, ids=lambda p: p.name)
def test_shipped_checkpoint_reproduces_its_recorded_metric_exactly(path: Path) -> None:
    if not path.with_suffix(".json").exists():
        pytest.fail(f"the checkpoint {path} is missing")
    checkpoint = load_checkpoint(path)
    recorded = checkpoint.meta["ci_check"]
    assert {k: recorded[k] for k in CI_CHECK_SET} == CI_CHECK_SET
    again = ci_check(checkpoint.model)
    assert again["auc"] == recorded["auc"]
    assert again["acc"] == recorded["acc"]
    assert again["mean_probability"] == pytest.approx(recorded["mean_probability"], abs=1e-6)


def test_shipped_checkpoint_has_the_documented_keys() -> None:
    meta = load_checkpoint(SHIPPED).meta
    for key in ("sha256", "config", "tau", "provenance", "metrics", "reference"):
        assert key in meta
    for split in ("test", "shifted"):
        assert set(meta["metrics"][split]) >= {
            "acc", "auc", "mcc", "avg_degree", "avg_edges", "std_edges"
        }  # fmt: skip
    prov = meta["provenance"]
    assert {"generator_version", "presets", "seed", "train_config"} <= set(prov)
    # the cue counterfactuals, the shift decomposed and the training health
    assert {"baselines", "ablations", "cue_effect", "shift_decomposition", "health"} <= set(meta)
    assert set(meta["cue_effect"]["sets"]) == {"cue_independent", "cue_always", "cue_never"}
    assert meta["health"]["jaccard"] == pytest.approx(1.0)
    assert meta["config"]["config_version"] == 4
    # the post-hoc outputs: a calibration fitted on validation, the shift score's reference
    assert meta["calibration"]["fitted_on"] == "validation"
    assert meta["config"]["calibration_scale"] == meta["calibration"]["scale"]
    assert {"shift", "uncertain_rule"} <= set(meta["reference"])
    assert meta["metrics"]["posthoc"]["test"]["ece"] <= 0.03
    assert "served_logit_effect" in meta["cue_effect"]


@pytest.mark.slow
def test_evaluate_per_seed_parts_merge_into_mean_tables(tmp_path: Path) -> None:
    def part(seed: int) -> Path:
        job = EvaluateJob(
            out=tmp_path / f"seed{seed}",
            protocol="paper",
            seeds=(seed,),
            variants=("curve", "dense_gcn"),
            sizes=ProtocolSizes(source=40, shifted=12),
            train=TrainConfig(epochs=1, batch_size=16),
            adaptation_sequences=30,
            fine_tune_epochs=1,
            oracle_epochs=1,
        )
        evaluate(job)
        return job.out / "evaluation.json"

    parts = [part(0), part(1)]
    merged = merge_reports(parts, tmp_path / "merged", checkpoint=None)
    runs = [r for r in merged.runs if r.variant == "curve"]
    assert [r.seed for r in runs] == [0, 1]
    # noise and adaptation are per run (curve only here) and averaged over the merged seeds
    assert set(merged.noise) == {"curve"} and set(merged.adaptation) == {"curve"}
    for key, column in (("noise", "sigma"), ("adaptation", "fraction")):
        for i, row in enumerate(getattr(merged, key)["curve"]):
            values = [getattr(r, key)[i]["auc"] for r in runs]
            assert row[column] == getattr(runs[0], key)[i][column]
            assert row["auc"]["mean"] == pytest.approx(sum(values) / 2)
            assert row["auc"]["n"] == 2
    auc = merged.summary["curve"].test["auc"]
    assert auc["mean"] == pytest.approx((runs[0].test["auc"] + runs[1].test["auc"]) / 2)
    # the merged file reads back to the same runs (unknown keys kept), summaries rebuilt
    again = EvaluationReport.from_dict(
        json.loads((tmp_path / "merged" / "evaluation.json").read_text())
    )
    assert [r.to_dict() for r in again.runs] == [r.to_dict() for r in merged.runs]
    markdown = (tmp_path / "merged" / "evaluation.md").read_text()
    assert "## Noise robustness" in markdown and "## Low-data adaptation" in markdown
