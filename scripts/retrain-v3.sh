#!/usr/bin/env bash
# curve-v3's runs: every variant trained with counterfactual clutter and the relative paired
# consistency term, ramped up over the first 5 epochs (curve_lab/train.py), windows protocol,
# the same data and budget as curve-v2's (scripts/retrain-v2.sh windows), one process per
# (variant, seed), JOBS at a time (one torch thread each). Resumable: a part whose evaluation.json exists is skipped. The post-hoc outputs
# (calibration, shift density) are fitted afterwards by `curve posthoc` (README, "curve-v3").
# Usage: scripts/retrain-v3.sh [JOBS]
set -euo pipefail
cd "$(dirname "$0")/.."
jobs=${1:-2}
epochs=30
export common_str="--protocol windows --threads 1 --source 1500 --shifted 600
    --windows-per-episode 4 --epochs $epochs --patience $epochs --no-adaptation
    --relative-consistency --consistency-warmup-epochs 5"
export parts=reports/v3/parts curve=.venv/bin/curve
order="curve:0 curve:1 curve:2 dense_gcn:0 dense_gcn:1 dense_gcn:2 no_intervention:0
       no_uncertainty:0 no_intervention:1 no_uncertainty:1 no_intervention:2 no_uncertainty:2"
mkdir -p "$parts"

run_one() {
    local variant=${1%%:*} seed=${1##*:} out
    out=$parts/$variant-seed$seed
    [ -f "$out/evaluation.json" ] && return 0
    # shellcheck disable=SC2086 # the flags travel as one string without spaces inside a flag
    "$curve" evaluate --out "$out" --seeds "$seed" --variants "$variant" $common_str \
        > "$out.log" 2>&1
}
export -f run_one
echo $order | tr ' ' '\n' | xargs -P "$jobs" -I{} bash -c 'run_one {}'
