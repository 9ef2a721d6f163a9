"""The paper's CURVE beside curve-v3: curve-v2's three windows-protocol seeds as variant
``curve_paper`` in ``reports/v3/parts`` (weights unchanged; a shift density, unfitted, added so
that ``curve posthoc`` fits the same post-hoc outputs as for curve-v3's runs).

    .venv/bin/python scripts/import-paper-curve.py
    .venv/bin/curve posthoc reports/v3/parts/curve_paper-seed*/models/*.json
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

from curve_core.checkpoint import load_checkpoint, save_checkpoint
from curve_core.model.curve import CurveModel

SIZES = {"source": 1500, "shifted": 600, "windows_per_episode": 4, "data_seed": 0}
VARIANT = "curve_paper"
ROOT = Path(__file__).resolve().parents[1]


def source_model(seed: int) -> Path:
    if seed == 0:  # the shipped curve-v2 is seed 0 of the windows retraining
        return ROOT / "weights/curve-v2"
    return ROOT / f"reports/windows/parts/curve-seed{seed}/models/curve-seed{seed}"


def main() -> None:
    for seed in (0, 1, 2):
        loaded = load_checkpoint(source_model(seed))
        part = ROOT / f"reports/v3/parts/{VARIANT}-seed{seed}"
        report = json.loads((ROOT / f"reports/windows/parts/curve-seed{seed}/evaluation.json")
                            .read_text())  # fmt: skip
        report["runs"] = [dict(r, variant=VARIANT) for r in report["runs"] if r["seed"] == seed]
        report.pop("summary", None)
        run = report["runs"][0]
        model = CurveModel(replace(loaded.config, shift_density=True))
        missing, unexpected = model.load_state_dict(loaded.model.state_dict(), strict=False)
        assert not unexpected and all(k.startswith("density.") for k in missing), missing
        prov = loaded.meta.get("provenance", {})
        meta = {
            "provenance": {
                "protocol": "windows",
                "variant": VARIANT,
                "seed": seed,
                "sizes": SIZES,
                "train_config": report["train_config"],
                "best_epoch": run["best_epoch"],
                "epochs_run": run["epochs_run"],
                "training_wall_seconds": run["train_seconds"],
                "imported_from": str(source_model(seed).relative_to(ROOT)),
                "source_sha256": loaded.sha256,
                **({"seed": prov["seed"]} if "seed" in prov else {}),
            },
            "health": loaded.meta.get("health") or run.get("health"),
            "history": loaded.meta.get("history", []),
        }
        save_checkpoint(model.eval(), part / "models" / f"{VARIANT}-seed{seed}",
                        name=VARIANT, version=loaded.version, meta=meta)  # fmt: skip
        (part / "evaluation.json").write_text(json.dumps(report, indent=2) + "\n")
        print(f"{part}: from {source_model(seed).relative_to(ROOT)}")


if __name__ == "__main__":
    main()
