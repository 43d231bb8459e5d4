#!/usr/bin/env bash
# The S-RN 3-block study: every condition (a config here) x seeds 0 1 2, 30 minutes of one
# core each, two runs at a time and nothing else on the machine. Run from the repository root
# after `cargo build --release`:
#
#   bash reports/learning/ablation-s3/run.sh train [OUT [SEED...]]   (default: runs/ablation-s3, seeds 0 1 2)
#   bash reports/learning/ablation-s3/run.sh verify [OUT]
#   bash reports/learning/ablation-s3/run.sh one OUT CONDITION SEED CORE   (one run, pinned to CORE)
#   autotelic-report compare reports/learning/ablation-s3/runs/*.json --reference "S-RN paper" \
#       --out reports/learning/ablation-s3/comparison
#
# `train` runs the five conditions of each SEED, two at a time, each pinned to one core
# (taskset) and stopped by `timeout` after 30 minutes of wall clock. Wall clock, not CPU time:
# with other work on the machine a CPU second buys less training (two runs budgeted 1,800 CPU
# seconds beside other jobs reached 33 epochs where the same condition reached 41 alone), so
# the machine must be left to the study while it runs. One seed of every condition runs in one
# sitting, so that the machine's speed on that day is shared by all five (machines here vary
# 3-4x from day to day); the pairing rotates with the seed (seed s starts at condition 2s mod 5)
# and the fifth run of a seed runs alone. A run is trained when OUT/<condition>-<seed>/done
# exists (it records the budget and the wall seconds); one cut short (the machine stopped) is
# started again from nothing, so each trained run had its whole 30 minutes.
#
# `verify` re-simulates every trained run's trace with autotelic-report (every episode, bit for
# bit) and records what the comparison needs in the repository, since run directories do not
# outlive the machine: runs/<condition>-<seed>.json (the report's run.json: evaluation tallies,
# the trace's length and BLAKE3, whether every episode verified), runs/<condition>-<seed>-metrics.csv
# (the training's own metrics) and runs/<condition>-<seed>.txt (budget, wall seconds, exit codes,
# the binaries). A recorded run is skipped by both commands. A trace that does not verify is
# recorded all the same (its run.json says so, and the comparison exits 3).
#
# BIN and REPORT name the binaries (default: the release build); keep one training binary for
# the runs of a seed.
set -uo pipefail
cd "$(dirname "$0")/../../.."
study=reports/learning/ablation-s3
record="$study/runs"
release="${CARGO_TARGET_DIR:-target}/release"
bin="${BIN:-$release/autotelic}"
report="${REPORT:-$release/autotelic-report}"
budget_secs="${BUDGET_SECS:-1800}"
conditions=(paper accumulated-hand fresh-cycles single-mlp before)
command="${1:-}"
out="${2:-runs/ablation-s3}"
shift $(($# < 2 ? $# : 2))
args=("$@")
seeds=("$@")
[ ${#seeds[@]} -eq 0 ] && seeds=(0 1 2)
need() {
    if [ ! -x "$1" ]; then
        echo "run.sh: $1 not found; run 'cargo build --release' first (or set CARGO_TARGET_DIR, BIN or REPORT)" >&2
        exit 1
    fi
}
mkdir -p "$out" "$record"

train_one() {
    local condition=$1 seed=$2 core=$3 dir="$out/$1-$2"
    [ -e "$dir/done" ] && return 0
    rm -rf "$dir"
    local started
    started=$(date +%s)
    timeout "$budget_secs" taskset -c "$core" "$bin" train --quiet \
        --config "$study/$condition.toml" --seed "$seed" --out "$dir" \
        > "$out/$condition-$seed.log" 2>&1
    local rc=$?
    # 124: stopped by its time budget, the expected end.
    if [ "$rc" -eq 124 ] || [ "$rc" -eq 0 ]; then
        echo "budget_wall_secs=$budget_secs ran_secs=$(($(date +%s) - started)) train_exit=$rc bin=$(basename "$bin") core=$core" > "$dir/done"
    fi
    echo "$condition seed $seed: exit $rc"
}

verify_one() {
    local name=$1 dir="$out/$1"
    [ -e "$record/$name.json" ] && return 0
    "$report" "$dir/trace.mcap" --out "$dir/report" --rerun off --quiet --jobs 1 \
        > "$dir/report.log" 2>&1
    local rc=$?
    # 3 is expected: a run stopped by its time budget has no summary section.
    if [ -e "$dir/report/run.json" ] && { [ "$rc" -eq 0 ] || [ "$rc" -eq 3 ]; }; then
        cp "$dir/report/run.json" "$record/$name.json"
        cp "$dir/metrics.csv" "$record/$name-metrics.csv"
        echo "$(cat "$dir/done") report_exit=$rc report=$(basename "$report") $(grep -m1 '^verified' "$dir/report.log" | tr -s ' ')" \
            > "$record/$name.txt"
    fi
    echo "$name: report exit $rc"
}

case "$command" in
train)
    need "$bin"
    pending=()
    for seed in "${seeds[@]}"; do
        for k in 0 1 2 3 4; do
            condition=${conditions[$(((k + 2 * seed) % 5))]}
            [ -e "$record/$condition-$seed.json" ] || [ -e "$out/$condition-$seed/done" ] ||
                pending+=("$condition $seed")
        done
    done
    i=0
    while [ $i -lt ${#pending[@]} ]; do
        train_one ${pending[$i]} 0 &
        if [ $((i + 1)) -lt ${#pending[@]} ]; then
            train_one ${pending[$((i + 1))]} 1 &
        fi
        wait
        i=$((i + 2))
    done
    ;;
one)
    need "$bin"
    if [ ${#args[@]} -ne 3 ]; then
        echo "usage: run.sh one OUT CONDITION SEED CORE" >&2
        exit 2
    fi
    train_one "${args[@]}"
    ;;
verify)
    need "$report"
    for done in "$out"/*/done; do
        [ -e "$done" ] || continue
        verify_one "$(basename "$(dirname "$done")")"
    done
    ;;
*)
    echo "usage: run.sh train [OUT [SEED...]] | run.sh verify [OUT] | run.sh one OUT CONDITION SEED CORE" >&2
    exit 2
    ;;
esac
