"""PNG plots of an evaluation (the optional ``plot`` extra: ``pip install -e '.[plot]'``).

- ``noise.png``: Acc and AUC against the box-noise sigma (mean ± std over seeds);
- ``adaptation.png``: AUC against the share of target labels (when the report has the table);
- ``uncertainty.png``: densities of the predictive uncertainty of correct and wrong predictions
  of a checkpoint, in-distribution and zero-shot;
- ``reliability.png``: the reliability diagram (15 equal-mass bins) of every run with post-hoc
  figures, source test and shifted side by side.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from curve_core.model.curve import CurveModel
from curve_lab.dataset import SequenceTensors
from curve_lab.metrics import uncertainty_by_correctness
from curve_lab.results import EvaluationReport
from curve_lab.train import predict

# The report's per-method tables that get a plot: key, row column, metrics, x label, title.
TABLE_PLOTS = (
    ("noise", "sigma", ("acc", "auc"), "box noise sigma", "Noise robustness, source test"),
    ("adaptation", "fraction", ("auc", "mcc"), "share of target labels",
     "Low-data adaptation to real_like"),
)  # fmt: skip


def _pyplot() -> Any:
    try:
        import matplotlib
    except ImportError as exc:  # the optional extra
        raise RuntimeError("plots need matplotlib: pip install -e '.[plot]'") from exc
    matplotlib.use("Agg")  # files only, no display
    import matplotlib.pyplot as plt

    return plt


def prediction_uncertainties(model: CurveModel, data: SequenceTensors) -> dict[str, np.ndarray]:
    """Predictive uncertainty of the model's correct and of its wrong predictions on ``data``."""
    out = predict(model, data)
    return uncertainty_by_correctness(out.probability, out.uncertainty, out.label)


def _metric_lines(ax: Any, rows_by_method: dict[str, list[dict]], key: str, metric: str) -> None:
    for method, rows in rows_by_method.items():
        x = np.asarray([r[key] for r in rows])
        mean = np.asarray([r[metric]["mean"] for r in rows]) * 100
        std = np.asarray([r[metric]["std"] for r in rows]) * 100
        seeds = rows[0][metric].get("n", 1)
        ax.plot(x, mean, marker="o", label=f"{method} ({seeds} seed{'s' * (seeds > 1)})")
        ax.fill_between(x, mean - std, mean + std, alpha=0.2)
    ax.set_ylabel(f"{metric.upper()} (%)")
    ax.grid(alpha=0.3)


def plot_table(
    rows_by_method: dict[str, list[dict]],
    key: str,
    metrics: Sequence[str],
    xlabel: str,
    title: str,
    path: Path,
) -> Path:
    """One panel per metric of a ``{method: rows}`` table of the report (noise, adaptation)."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(metrics), figsize=(5 * len(metrics), 3.8), squeeze=False)
    for ax, metric in zip(axes[0], metrics, strict=True):
        _metric_lines(ax, rows_by_method, key, metric)
        ax.set_xlabel(xlabel)
    axes[0][0].legend()
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_uncertainty(splits: dict[str, dict[str, np.ndarray]], title: str, path: Path) -> Path:
    """Histogram densities of correct vs wrong uncertainty, one panel per split."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(splits), figsize=(5 * len(splits), 3.8), squeeze=False)
    values = np.concatenate([v for groups in splits.values() for v in groups.values()])
    bins = np.linspace(float(values.min()), float(values.max()), 30)
    for ax, (split, groups) in zip(axes[0], splits.items(), strict=True):
        for name, u in groups.items():
            if len(u):
                label = f"{name} (n={len(u)}, mean {u.mean():.3f})"
                ax.hist(u, bins=bins, density=True, alpha=0.5, label=label)
        ax.set_title(split)
        ax.set_xlabel("predictive uncertainty")
        ax.set_ylabel("density")
        ax.legend()
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_reliability(results: EvaluationReport, path: Path) -> Path | None:
    """Observed positive rate against mean probability per bin, one line per run."""
    runs = [r for r in results.runs if r.posthoc]
    if not runs:
        return None
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.5), sharey=True)
    for ax, split in zip(axes, ("test", "shifted"), strict=True):
        ax.plot([0, 1], [0, 1], color="grey", linestyle=":", label="calibrated")
        for run in runs:
            bins = run.posthoc[split]["reliability"]
            ece = run.posthoc[split]["ece"]
            ax.plot([b["p"] for b in bins], [b["rate"] for b in bins], marker="o",
                    label=f"{run.variant} seed {run.seed} (ECE {ece:.3f})")  # fmt: skip
        ax.set_xscale("symlog", linthresh=0.05)
        ax.set_yscale("symlog", linthresh=0.05)
        ax.set_xlabel("mean predicted probability")
        ax.set_title("source test" if split == "test" else "zero-shot shifted")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axes[0].set_ylabel("observed collision rate")
    fig.suptitle(f"Reliability, 15 equal-mass bins ({results.protocol} protocol)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_report(
    results: EvaluationReport,
    out: Path,
    uncertainty: dict[str, dict[str, np.ndarray]] | None = None,
    model_name: str = "",
) -> list[Path]:
    """Write every plot the report (and optionally a checkpoint's uncertainties) supports."""
    out.mkdir(parents=True, exist_ok=True)
    protocol = results.protocol
    written = []
    for key, column, metrics, xlabel, title in TABLE_PLOTS:
        if getattr(results, key):
            title = f"{title} ({protocol} protocol)"
            path = out / f"{key}.png"
            written.append(plot_table(getattr(results, key), column, metrics, xlabel, title, path))
    if (reliability := plot_reliability(results, out / "reliability.png")) is not None:
        written.append(reliability)
    if uncertainty is not None:
        title = f"Uncertainty of correct vs wrong predictions: {model_name} ({protocol} protocol)"
        written.append(plot_uncertainty(uncertainty, title, out / "uncertainty.png"))
    return written


def plot_command(report: Path, out: Path, checkpoint: Path | None = None) -> list[Path]:
    """``curve plot``: the report's plots, plus the checkpoint's uncertainty densities on the
    report's benchmark (regenerated by seed) when ``checkpoint`` is given."""
    import json

    from curve_core.checkpoint import load_checkpoint
    from curve_lab.experiments import ProtocolSizes, build_benchmark

    results = EvaluationReport.from_dict(json.loads(report.read_text()))
    uncertainty, name = None, ""
    if checkpoint is not None:
        loaded = load_checkpoint(checkpoint)
        bench = build_benchmark(results.protocol, loaded.config, ProtocolSizes(**results.sizes))
        uncertainty = {
            "in-distribution (source test)": prediction_uncertainties(loaded.model, bench.test),
            "zero-shot (shifted)": prediction_uncertainties(loaded.model, bench.shifted),
        }
        name = checkpoint.name
    return plot_report(results, out, uncertainty, name)
