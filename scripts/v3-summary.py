"""The card's per-run and per-variant tables, from the merged report of curve-v3's runs.

    .venv/bin/python scripts/v3-summary.py [reports/v3/evaluation.json]

prints two Markdown tables: one row per variant, mean ± std (population, as ``curve report``)
over its seeds, and one row per run. Every figure is read from the report that
``scripts/finish-v3.sh`` writes (the cue effect from ``curve diagnose``); only the means are
computed here.
"""

from __future__ import annotations

import json
import statistics
import sys
from collections import defaultdict
from pathlib import Path
from typing import Any

COLUMNS = {
    "ID AUC": lambda r: 100 * r["test"]["auc"],
    "OOD AUC": lambda r: 100 * r["shifted"]["auc"],
    "ID ECE": lambda r: r["posthoc"]["test"]["ece"],
    "ID Brier": lambda r: r["posthoc"]["test"]["brier"],
    "OOD ECE": lambda r: r["posthoc"]["shifted"]["ece"],
    "shift AUROC": lambda r: r["posthoc"]["shift_auroc"].get("shift"),
    "shift AUROC, negatives": lambda r: r["posthoc"]["shift_auroc"].get("shift_negatives"),
    "cue effect, raw": lambda r: (r.get("diagnostics") or {}).get("cue_logit_effect"),
    "cue effect, served": lambda r: (r.get("diagnostics") or {}).get("cue_logit_effect_served"),
    "DoTA AUC": lambda r: (
        100 * r["dota_zero_shot"]["auc_peak_probability"] if r.get("dota_zero_shot") else None
    ),
}
DIGITS = {"ID AUC": 2, "OOD AUC": 2, "DoTA AUC": 1}


def _fmt(name: str, value: float | None) -> str:
    if value is None:
        return "–"
    digits = DIGITS.get(name, 3)
    return f"{value:+.{digits}f}" if name.startswith("cue") else f"{value:.{digits}f}"


def _value(name: str, run: dict[str, Any]) -> float | None:
    try:
        return COLUMNS[name](run)
    except (KeyError, TypeError):
        return None


def per_run(runs: list[dict[str, Any]]) -> list[str]:
    head = ["run", "best epoch", "val AUC", "Platt a", *COLUMNS]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in sorted(runs, key=lambda r: (r["variant"], r["seed"])):
        scale = (r.get("calibration") or {}).get("scale")
        cells = [
            f"{r['variant']} seed {r['seed']}",
            f"{r['best_epoch']} of {r['epochs_run']}",
            f"{r['val_auc']:.3f}",
            "–" if scale is None else f"{scale:.2f}",
            *(_fmt(name, _value(name, r)) for name in COLUMNS),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def per_variant(runs: list[dict[str, Any]]) -> list[str]:
    by_variant: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for r in runs:
        by_variant[r["variant"]].append(r)
    head = ["variant", "seeds", *COLUMNS]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for variant, rs in sorted(by_variant.items()):
        cells = [variant, ",".join(str(r["seed"]) for r in sorted(rs, key=lambda r: r["seed"]))]
        for name in COLUMNS:
            values = [v for r in rs if (v := _value(name, r)) is not None]
            if not values:
                cells.append("–")
            elif len(values) == 1:
                cells.append(_fmt(name, values[0]))
            else:
                spread = _fmt(name, statistics.pstdev(values)).lstrip("+")
                cells.append(f"{_fmt(name, statistics.mean(values))} ± {spread}")
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def main(path: Path) -> None:
    runs = json.loads(path.read_text())["runs"]
    print("\n".join(per_variant(runs)))
    print()
    print("\n".join(per_run(runs)))


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "reports/v3/evaluation.json"))
