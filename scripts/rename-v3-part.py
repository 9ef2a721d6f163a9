"""Rename a part of reports/v3 to another variant name (its report and its saved model), so
that curve-v3's first training (plain consistency) keeps its rows beside the runs that
replace it: ``scripts/rename-v3-part.py curve-seed0 curve_mse``.
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

from curve_core.checkpoint import load_checkpoint, save_checkpoint
from curve_lab.finalise import STRUCTURAL

PARTS = Path(__file__).resolve().parents[1] / "reports/v3/parts"


def rename(part_name: str, variant: str) -> Path:
    _, seed = part_name.rsplit("-seed", 1)
    old, new = PARTS / part_name, PARTS / f"{variant}-seed{seed}"
    report = json.loads((old / "evaluation.json").read_text())
    report["runs"] = [dict(r, variant=variant) for r in report["runs"]]
    report.pop("summary", None)
    new.mkdir(parents=True, exist_ok=False)
    (new / "evaluation.json").write_text(json.dumps(report, indent=2) + "\n")
    for model_json in sorted((old / "models").glob("*.json")):
        loaded = load_checkpoint(model_json)
        meta = {k: v for k, v in loaded.meta.items() if k not in STRUCTURAL}
        meta["provenance"] = dict(
            meta.get("provenance", {}), variant=variant, renamed_from=part_name
        )
        out = new / "models" / f"{variant}-seed{seed}"
        save_checkpoint(loaded.model, out, name=variant, version=loaded.version, meta=meta)
    if (PARTS / f"{part_name}.log").is_file():
        shutil.move(PARTS / f"{part_name}.log", PARTS / f"{variant}-seed{seed}.log")
    shutil.rmtree(old)
    return new


if __name__ == "__main__":
    print(rename(sys.argv[1], sys.argv[2]))
