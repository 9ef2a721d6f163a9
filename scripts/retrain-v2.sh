#!/usr/bin/env bash
# Issue 12: retrain every variant of curve-v2 at equal epochs, one process per (variant, seed),
# two at a time (one torch thread each, the 2-core machine). Resumable: a part whose
# evaluation.json exists is skipped, so rerunning the script finishes what an interrupted one
# left. Usage: scripts/retrain-v2.sh windows|paper [JOBS]
set -euo pipefail
cd "$(dirname "$0")/.."
protocol=${1:?windows or paper}
jobs=${2:-2}
curve=.venv/bin/curve
if [ "$protocol" = windows ]; then
    epochs=30
    common=(--protocol windows --threads 1 --no-clutter-augment --source 1500 --shifted 600
            --windows-per-episode 4
            --epochs "$epochs" --patience "$epochs")
    # CURVE seed 0 is the shipped checkpoint (trained by `curve train`, same data and budget).
    order="curve:0 dense_gcn:0 curve:1 dense_gcn:1 no_intervention:0 no_uncertainty:0 curve:2
           dense_gcn:2 no_intervention:1 no_uncertainty:1 no_intervention:2 no_uncertainty:2
           rs2g_0.25:0 rs2g_0.6:0 rs2g_0.25:1 rs2g_0.6:1 rs2g_0.25:2 rs2g_0.6:2
           rule_based:0 rule_based:1 rule_based:2"
else
    epochs=40
    common=(--protocol paper --threads 1 --no-clutter-augment --epochs "$epochs"
            --patience "$epochs")
    order="curve:0 dense_gcn:0 curve:1 dense_gcn:1 no_intervention:0 no_uncertainty:0 curve:2
           dense_gcn:2 no_intervention:1 no_uncertainty:1 no_intervention:2 no_uncertainty:2"
fi
parts=reports/$protocol/parts
mkdir -p "$parts"

run_one() {
    local variant=${1%%:*} seed=${1##*:} out
    out=$parts/$variant-seed$seed
    [ -f "$out/evaluation.json" ] && return 0
    if [ "$protocol" = windows ] && [ "$variant" = curve ] && [ "$seed" = 0 ]; then
        [ -f weights/curve-v2.json ] ||
            "$curve" train --out weights/curve-v2 "${train[@]}" \
                > "$parts/train-curve-seed0.log" 2>&1
        "$curve" evaluate --out "$out" --seeds 0 --variants --checkpoint weights/curve-v2 \
            "${common[@]}" --no-adaptation > "$out.log" 2>&1
    else
        "$curve" evaluate --out "$out" --seeds "$seed" --variants "$variant" "${common[@]}" \
            --no-adaptation > "$out.log" 2>&1
    fi
}
export -f run_one
export protocol parts curve
export common_str="${common[*]}"
# xargs runs each (variant, seed) in its own bash; the flags travel as a string (no spaces in
# any of them).
echo $order | tr ' ' '\n' | xargs -P "$jobs" -I{} bash -c \
    'common=($common_str); train=("${common[@]}"); run_one {}'
