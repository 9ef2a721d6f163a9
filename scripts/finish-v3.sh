#!/usr/bin/env bash
# After scripts/retrain-v3.sh: fit every saved run model's post-hoc outputs (calibration on
# validation, shift density on train; `curve posthoc`), ship the CURVE seed with the best
# validation AUC as weights/curve-v3, merge the parts into reports/v3, measure the cue
# diagnostics on every model (kept in each part too), plot, and run the behavioural suite on
# the shipped checkpoint. Every step rewrites its outputs; rerun freely.
# The paper's CURVE (curve-v2's seeds, variant curve_paper) is imported first by
# scripts/import-paper-curve.py.
set -euo pipefail
cd "$(dirname "$0")/.."
curve=".venv/bin/curve"
parts=reports/v3/parts
models=$(ls $parts/*/models/*.json)
"$curve" posthoc --threads 1 $models
best=$(.venv/bin/python -c '
import json, pathlib
runs = [r for p in sorted(pathlib.Path("reports/v3/parts").glob("curve-seed*/evaluation.json"))
        for r in json.loads(p.read_text())["runs"]]
print(max(runs, key=lambda r: r["val_auc"])["seed"])')
echo "shipping curve seed $best (the best validation AUC)"
"$curve" posthoc --threads 1 --ship $parts/curve-seed$best/models/curve-seed$best weights/curve-v3
"$curve" report $parts/*/evaluation.json --out reports/v3 --checkpoint weights/curve-v3
others=$(ls $parts/*/models/*.json | grep -v "/curve-seed$best.json")
"$curve" diagnose reports/v3/evaluation.json --models $others --checkpoint weights/curve-v3
"$curve" plot reports/v3/evaluation.json --out reports/v3/plots
"$curve" bench behaviour weights/curve-v3 --json reports/v3/behaviour.json | tee reports/v3/behaviour.md
