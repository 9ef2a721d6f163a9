#!/usr/bin/env bash
# curve-v3's runs: every variant trained 20 more epochs from its own curve-v2-recipe training
# (the windows protocol's runs, reports/windows/parts; CURVE's are the curve_paper parts, curve-v2's
# seeds) with counterfactual clutter and the relative paired consistency term
# (curve_lab/counterfactual.py), the best epoch chosen on validation with its clutter resampled,
# the same data as curve-v2's. One process per (variant, seed), JOBS at a time (one torch thread
# each). Resumable: a part whose evaluation.json exists is skipped. From scratch, the relative
# term kept 3 of 4 runs from learning the label at all (reports/v3/parts/curve_scratch*-seed*.log;
# the two that learnt: curve_scratch-seed1, curve_scratch_ramp-seed0, trained with
# --relative-consistency [--consistency-warmup-epochs 5] and the flags of scripts/retrain-v2.sh).
# Usage: [ORDER="variant:seed ..."] scripts/retrain-v3.sh [JOBS]
set -euo pipefail
cd "$(dirname "$0")/.."
jobs=${1:-2}
epochs=20
export common_str="--protocol windows --threads 1 --source 1500 --shifted 600
    --windows-per-episode 4 --epochs $epochs --patience $epochs --lr 1e-3 --no-adaptation
    --relative-consistency --select-counterfactual"
export parts=reports/v3/parts curve=.venv/bin/curve
order=${ORDER:-"curve:0 curve:1 curve:2 dense_gcn:0 dense_gcn:1 dense_gcn:2 no_intervention:0
       no_uncertainty:0 no_intervention:1 no_uncertainty:1 no_intervention:2 no_uncertainty:2"}
mkdir -p "$parts"

run_one() {
    local variant=${1%%:*} seed=${1##*:} out init
    out=$parts/$variant-seed$seed
    [ -f "$out/evaluation.json" ] && return 0
    if [ "$variant" = curve ]; then
        init="$parts/curve_paper-seed{seed}/models/curve_paper-seed{seed}"
    else
        init="reports/windows/parts/{variant}-seed{seed}/models/{variant}-seed{seed}"
    fi
    # shellcheck disable=SC2086 # the flags travel as one string without spaces inside a flag
    "$curve" evaluate --out "$out" --seeds "$seed" --variants "$variant" $common_str \
        --init-from "$init" > "$out.log" 2>&1
}
export -f run_one
echo $order | tr ' ' '\n' | xargs -P "$jobs" -I{} bash -c 'run_one {}'
