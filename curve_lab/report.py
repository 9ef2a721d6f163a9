"""Markdown tables of the evaluation results (the JSON holds the same numbers, unrounded)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from curve_lab.results import VariantSummary

MAIN_COLUMNS = ("acc", "auc", "mcc")
GRAPH_COLUMNS = ("avg_degree", "avg_edges", "std_edges")
PERCENT = {"acc", "auc", "mcc"}


def cell(stat: dict[str, float] | float, key: str = "") -> str:
    """``mean ± std`` (percent for risk metrics), or a plain number."""
    scale = 100.0 if key in PERCENT else 1.0
    if isinstance(stat, dict):
        mean, std = stat["mean"], stat["std"]
        if math.isnan(mean):
            return "n/a"
        return (
            f"{mean * scale:.2f} ± {std * scale:.2f}"
            if stat.get("n", 1) > 1
            else f"{mean * scale:.2f}"
        )
    return "n/a" if math.isnan(stat) else f"{stat * scale:.2f}"


def table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines)


def main_table(summary: dict[str, VariantSummary], variants: Sequence[str]) -> str:
    header = ["Method", *(f"ID {c}" for c in MAIN_COLUMNS), *(f"OOD {c}" for c in MAIN_COLUMNS)]
    header += ["Avg Deg", "Avg Edges", "Std Edges"]
    rows = []
    for name in variants:
        if name not in summary:
            continue
        test, shifted = summary[name].test, summary[name].shifted
        rows.append(
            [name]
            + [cell(test[c], c) for c in MAIN_COLUMNS]
            + [cell(shifted[c], c) for c in MAIN_COLUMNS]
            + [cell(test[c], c) for c in GRAPH_COLUMNS]
        )
    return table(header, rows)


def ablation_table(summary: dict[str, VariantSummary], variants: Sequence[str]) -> str:
    rows = []
    for name in variants:
        if name not in summary:
            continue
        test, shifted = summary[name].test, summary[name].shifted
        risk = [" / ".join(cell(split[k], k) for k in MAIN_COLUMNS) for split in (test, shifted)]
        rows.append([name, *risk, cell(test["avg_degree"])])
    return table(["Variant", "ID Acc / AUC / MCC", "OOD Acc / AUC / MCC", "Avg Deg"], rows)


def separation_table(summary: dict[str, VariantSummary], variants: Sequence[str]) -> str:
    rows = []
    for name in variants:
        if name not in summary:
            continue
        sep = summary[name].separation
        rows.append(
            [name]
            + [cell(sep[split][k]) for split in ("test", "shifted") for k in ("mu_cor", "mu_wro")]
        )
    return table(["Method", "ID mu_cor", "ID mu_wro", "OOD mu_cor", "OOD mu_wro"], rows)


def curve_rows(rows_by_method: dict[str, list[dict[str, Any]]], key: str) -> str:
    """A table with one row per ``key`` value (sigma, fraction) and Acc/AUC/MCC per method."""
    methods = list(rows_by_method)
    header = [key] + [f"{m} {c}" for m in methods for c in MAIN_COLUMNS]
    first = rows_by_method[methods[0]]
    rows = []
    for i, row in enumerate(first):
        line = [f"{row[key]:g}"]
        for m in methods:
            r = rows_by_method[m][i]
            line += [cell(r[c], c) for c in MAIN_COLUMNS]
        rows.append(line)
    return table(header, rows)


def _per_seed(values: Sequence[Any], fmt: str = "{}") -> str:
    return ", ".join("—" if v is None else fmt.format(v) for v in values)


def health_table(summary: dict[str, VariantSummary], variants: Sequence[str]) -> str:
    """Budget and training health per seed (the targets: KL by epoch 10, no epoch of low
    validation AUC, train-vs-eval graph Jaccard >= 0.8)."""
    rows = []
    for name in variants:
        if name not in summary:
            continue
        s, h = summary[name], summary[name].health
        rows.append(
            [
                name,
                _per_seed(s.epochs_run),
                _per_seed(s.best_epoch),
                _per_seed(h.get("kl_passes_epoch", [])),
                _per_seed([None if v is None else len(v) for v in h.get("low_auc_epochs", [])]),
                _per_seed(h.get("jaccard", []), "{:.2f}"),
                _per_seed(h.get("type_entropy", []), "{:.2f}"),
                _per_seed(h.get("clutter_silenced", []), "{:.2f}"),
            ]
        )
    header = [
        "Method",
        "epochs",
        "best epoch",
        "KL ≥ 0.3 at epoch",
        "epochs > 5 with val AUC < 0.5",
        "train/eval Jaccard",
        "type entropy (bits)",
        "light/sign silenced",
    ]
    return table(header, rows)


def logit_cell(stat: dict[str, float]) -> str:
    """A logit difference, signed, to 3 decimals."""
    if stat.get("n", 1) > 1:
        return f"{stat['mean']:+.3f} ± {stat['std']:.3f}"
    return f"{stat['mean']:+.3f}"


CUE_COLUMNS = ("cue_independent", "cue_always", "cue_never")


def _diagnosed(
    summary: dict[str, VariantSummary], variants: Sequence[str]
) -> list[tuple[str, dict[str, Any]]]:
    """``(name, diagnostics)`` of the variants that ``curve diagnose`` measured, in order."""
    return [
        (n, summary[n].diagnostics) for n in variants if n in summary and summary[n].diagnostics
    ]


def cue_table(summary: dict[str, VariantSummary], variants: Sequence[str]) -> str:
    """AUC on the cue counterfactuals and the cue logit effect (always minus never), on the raw
    logit and on the logit of the calibrated probability the service returns."""
    rows = [
        [name]
        + [cell(d[f"cue.{k}.auc"], "auc") for k in CUE_COLUMNS]
        + [logit_cell(d["cue_logit_effect"])]
        + [logit_cell(d["cue_logit_effect_served"]) if "cue_logit_effect_served" in d else "n/a"]
        for name, d in _diagnosed(summary, variants)
    ]
    header = ["Method", "AUC cue 0.5/0.5", "AUC cue 1/1", "AUC cue 0/0", "cue logit effect"]
    return table([*header, "served logit effect"], rows)


CALIBRATION_COLUMNS = (
    ("test.ece", "ID ECE"),
    ("test.brier", "ID Brier"),
    ("test.brier_constant", "ID Brier (constant)"),
    ("test.mean_probability", "ID mean p"),
    ("shifted.ece", "OOD ECE"),
    ("shifted.brier", "OOD Brier"),
    ("shifted.brier_constant", "OOD Brier (constant)"),
)
SHIFT_SIGNAL_COLUMNS = (
    ("shift_auroc.shift", "shift score"),
    ("shift_auroc.shift_negatives", "shift score, negatives"),
    ("shift_auroc.uncertainty", "uncertainty"),
    ("shift_auroc.uncertainty_negatives", "uncertainty, negatives"),
    ("shift_auroc.probability", "probability"),
    ("error_auroc_shifted.shift", "OOD errors: shift score"),
    ("error_auroc_shifted.uncertainty", "OOD errors: uncertainty"),
)


def _posthoc(
    summary: dict[str, VariantSummary], variants: Sequence[str]
) -> list[tuple[str, dict[str, Any]]]:
    return [(n, summary[n].posthoc) for n in variants if n in summary and summary[n].posthoc]


def _figure(stats: dict[str, Any], key: str) -> str:
    return cell(stats[key], "") if key in stats else "n/a"


def calibration_table(summary: dict[str, VariantSummary], variants: Sequence[str]) -> str:
    """ECE (15 equal-mass bins), Brier and a constant's Brier at the split's base rate."""
    rows = [
        [name, *(_figure(d, key) for key, _ in CALIBRATION_COLUMNS)]
        for name, d in _posthoc(summary, variants)
    ]
    return table(["Method", *(title for _, title in CALIBRATION_COLUMNS)], rows)


def shift_signal_table(summary: dict[str, VariantSummary], variants: Sequence[str]) -> str:
    """AUROC of each output for telling shifted from source test windows, and for the errors
    at 0.5 on shifted."""
    rows = [
        [name, *(_figure(d, key) for key, _ in SHIFT_SIGNAL_COLUMNS)]
        for name, d in _posthoc(summary, variants)
    ]
    return table(["Method", *(title for _, title in SHIFT_SIGNAL_COLUMNS)], rows)


SHIFT_COLUMNS = ("camera", "weather", "cue_removed", "shifted_source_conflicts", "shifted")


def shift_table(summary: dict[str, VariantSummary], variants: Sequence[str]) -> str:
    """AUC on the source test split, on each part of the shift alone, and on shifted."""
    rows = [
        [name, cell(summary[name].test["auc"], "auc")]
        + [cell(d[f"shift.{k}.auc"], "auc") for k in SHIFT_COLUMNS]
        for name, d in _diagnosed(summary, variants)
    ]
    header = [
        "Method",
        "source test",
        "camera only",
        "weather only",
        "cue removed only",
        "shifted, source conflict types",
        "shifted (all)",
    ]
    return table(header, rows)


def spread_table(summary: dict[str, VariantSummary], variants: Sequence[str]) -> str:
    """sigma_ij and alpha_ij (mean ± std over pairs) on source validation vs shifted, per seed."""
    rows = []
    for name in (n for n in variants if n in summary):
        spreads = summary[name].health.get("relation_spread")
        for seed, spread in zip(summary[name].seeds, spreads or [], strict=bool(spreads)):
            if not spread:
                continue
            src, sh = spread["source"], spread["shifted"]
            rows.append(
                [
                    f"{name} seed {seed}",
                    f"{src['sigma_mean']:.3f} ± {src['sigma_std']:.3f}",
                    f"{sh['sigma_mean']:.3f} ± {sh['sigma_std']:.3f}",
                    f"{src['alpha_mean']:.3f} ± {src['alpha_std']:.3f}",
                    f"{sh['alpha_mean']:.3f} ± {sh['alpha_std']:.3f}",
                    f"{src['correction']:.3f} / {src['mu_norm']:.3f}",
                ]
            )
    header = [
        "Run",
        "sigma_ij source",
        "sigma_ij shifted",
        "alpha_ij source",
        "alpha_ij shifted",
        "‖α z_s‖ / ‖mu_ij‖ source",
    ]
    return table(header, rows)
