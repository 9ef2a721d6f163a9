"""The training pipeline end to end on tiny data, and the shipped checkpoint's recorded figure."""

from __future__ import annotations

from pathlib import Path

import pytest

from curve_core.checkpoint import load_checkpoint
from curve_core.evaluation import CI_CHECK_SET, ci_check
from curve_core.experiments import ProtocolSizes
from curve_core.pipeline import TrainJob, train_shipped
from curve_core.train import TrainConfig

REPO = Path(__file__).resolve().parents[2]
SHIPPED = REPO / "weights" / "curve-v1"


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
    for key in ("provenance", "metrics", "reference", "ci_check"):
        assert key in loaded.meta
    for split in ("test", "shifted"):
        assert set(meta["metrics"][split]) >= {"acc", "auc", "mcc", "avg_degree", "avg_edges"}
    assert loaded.meta["provenance"]["epochs_run"] == 2
    assert loaded.meta["reference"]["uncertainty_threshold"] > 0


def test_shipped_checkpoint_reproduces_its_recorded_metric_exactly() -> None:
    if not SHIPPED.with_suffix(".json").exists():
        pytest.fail("the shipped checkpoint weights/curve-v1 is missing")
    checkpoint = load_checkpoint(SHIPPED)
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
