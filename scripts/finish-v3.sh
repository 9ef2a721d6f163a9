#!/usr/bin/env bash
# After scripts/retrain-v3.sh: fit every saved run model's post-hoc outputs (calibration on
# validation, shift density on train; `curve posthoc`; FIT=0 skips it for models that have them),
# ship MODEL (default: the v3 run with the best validation AUC, curve_scratch seed 1) as
# weights/curve-v3, merge the parts into reports/v3, measure the cue
# diagnostics on every model (kept in each part too), plot, and run the behavioural suite on
# the shipped checkpoint. Every step rewrites its outputs; rerun freely.
# The paper's CURVE (curve-v2's seeds, variant curve_paper) is imported first by
# scripts/import-paper-curve.py.
set -euo pipefail
# Usage: [FIT=0] scripts/finish-v3.sh [MODEL]
cd "$(dirname "$0")/.."
curve=".venv/bin/curve"
parts=reports/v3/parts
models=$(ls $parts/*/models/*.json)
[ "${FIT:-1}" = 1 ] && "$curve" posthoc --threads 1 $models
shipped=${1:-$parts/curve_scratch-seed1/models/curve_scratch-seed1.json}
"$curve" posthoc --threads 1 --ship "$shipped" weights/curve-v3
"$curve" report $parts/*/evaluation.json --out reports/v3 --checkpoint weights/curve-v3
"$curve" diagnose reports/v3/evaluation.json --models $models --checkpoint weights/curve-v3
"$curve" plot reports/v3/evaluation.json --out reports/v3/plots
"$curve" bench behaviour weights/curve-v3 --json reports/v3/behaviour.json | tee reports/v3/behaviour.md
