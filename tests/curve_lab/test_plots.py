"""The evaluation's PNG plots and the correct/wrong split of uncertainties behind them."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from curve_core.checkpoint import save_checkpoint
from curve_core.cli import main
from curve_core.model.curve import CurveModel
from curve_lab.metrics import uncertainty_by_correctness, uncertainty_separation
from curve_lab.plots import plot_report
from curve_lab.results import EvaluationReport
from tests.factories import tiny_config

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _cell(value: float, n: int = 3) -> dict[str, float]:
    return {"mean": value, "std": 0.01, "n": n}


def _table(key: str, xs: list[float]) -> list[dict[str, object]]:
    return [{key: x, "acc": _cell(0.9 - x), "auc": _cell(0.8), "mcc": _cell(0.4)} for x in xs]


def _is_png(path: Path) -> bool:
    return path.read_bytes()[:8] == PNG_MAGIC and path.stat().st_size > 1000


def test_uncertainty_split_follows_the_threshold() -> None:
    probability = np.array([0.9, 0.2, 0.6, 0.4])
    label = np.array([1, 0, 0, 1])
    uncertainty = np.array([0.1, 0.2, 0.7, 0.5])
    groups = uncertainty_by_correctness(probability, uncertainty, label)
    np.testing.assert_array_equal(groups["correct"], [0.1, 0.2])
    np.testing.assert_array_equal(groups["wrong"], [0.7, 0.5])
    sep = uncertainty_separation(probability, uncertainty, label)
    assert sep["mu_cor"] == pytest.approx(0.15) and sep["n_wro"] == 2


def test_plot_report_writes_one_png_per_table(tmp_path: Path) -> None:
    results = EvaluationReport(
        protocol="paper",
        benchmark={},
        train_config={},
        sizes={},
        noise={"curve": _table("sigma", [0.0, 0.1]), "rs2g_0.25": _table("sigma", [0.0, 0.1])},
        adaptation={"curve": _table("fraction", [0.0, 0.01, 1.0])},
    )
    rng = np.random.default_rng(0)
    uncertainty = {
        split: {"correct": rng.uniform(0.1, 0.4, 50), "wrong": rng.uniform(0.3, 0.6, 9)}
        for split in ("ID", "OOD")
    }
    written = plot_report(results, tmp_path, uncertainty, "tiny")
    assert [p.name for p in written] == ["noise.png", "adaptation.png", "uncertainty.png"]
    assert all(_is_png(p) for p in written)
    # a report without those tables and no checkpoint plots nothing
    empty = EvaluationReport(protocol="paper", benchmark={}, train_config={}, sizes={})
    assert plot_report(empty, tmp_path / "none") == []


def test_curve_plot_command_plots_a_checkpoint_on_the_reports_benchmark(tmp_path: Path) -> None:
    save_checkpoint(CurveModel(tiny_config()).eval(), tmp_path / "tiny")
    report = {
        "protocol": "paper",
        "benchmark": {},
        "train_config": {},
        "sizes": {"source": 20, "shifted": 8, "windows_per_episode": 1, "data_seed": 0},
        "runs": [],
        "noise": {"curve": _table("sigma", [0.0, 0.05])},
    }
    (tmp_path / "evaluation.json").write_text(json.dumps(report))
    out = tmp_path / "plots"
    args = ["plot", str(tmp_path / "evaluation.json"), "--out", str(out)]
    assert main([*args, "--checkpoint", str(tmp_path / "tiny")]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["noise.png", "uncertainty.png"]
    assert all(_is_png(p) for p in out.iterdir())
