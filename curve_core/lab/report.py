"""Markdown tables of the evaluation results (the JSON holds the same numbers, unrounded)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from curve_core.lab.results import VariantSummary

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
