#!/usr/bin/env bash
# The S-RN 3-block study: every condition (a config here) x seeds 0 1 2, 30 minutes of one
# core each, two runs at a time and nothing else on the machine. Run from the repository root
# after `cargo build --release`:
#
#   bash reports/learning/ablation-s3/run.sh [OUT]      (OUT default: runs/ablation-s3)
#
# BIN names the binary (default: the release build); keep one binary for the whole study.
# Each run is pinned to one core (taskset) and stopped by `timeout` after 30 minutes of wall
# clock. Wall clock, not CPU time: with other work on the machine a CPU second buys less
# training (two runs budgeted 1,800 CPU seconds beside other jobs reached 33 epochs where the
# same condition reached 41 alone), so the machine must be left to the study while it runs.
# A run is done when OUT/<condition>-<seed>/done exists (it records the budget and the
# wall seconds); a run that was cut short (the machine stopped) is started again from
# nothing, so each done run had its whole 30 minutes. Then compare, with the paper's defaults
# as the reference:
#
#   autotelic-report OUT/*/trace.mcap --reference "S-RN paper" --out reports/learning/ablation-s3/comparison
set -uo pipefail
cd "$(dirname "$0")/../../.."
bin="${BIN:-${CARGO_TARGET_DIR:-target}/release/autotelic}"
out="${1:-runs/ablation-s3}"
budget_secs="${BUDGET_SECS:-1800}"
if [ ! -x "$bin" ]; then
    echo "run.sh: $bin not found; run 'cargo build --release' first (or set CARGO_TARGET_DIR or BIN)" >&2
    exit 1
fi
mkdir -p "$out"
jobs=()
for seed in 0 1 2; do
    for condition in paper accumulated-hand fresh-cycles single-mlp before; do
        jobs+=("$condition $seed")
    done
done
one() {
    local condition=$1 seed=$2 dir="$out/$1-$2"
    [ -e "$dir/done" ] && return 0
    rm -rf "$dir"
    local started
    started=$(date +%s)
    timeout "$budget_secs" taskset -c "$3" "$bin" train --quiet \
        --config "reports/learning/ablation-s3/$condition.toml" --seed "$seed" --out "$dir" \
        > "$out/$condition-$seed.log" 2>&1
    local rc=$?
    # 124: stopped by its time budget, the expected end.
    if [ "$rc" -eq 124 ] || [ "$rc" -eq 0 ]; then
        echo "budget wall_secs=$budget_secs ran_secs=$(($(date +%s) - started)) exit=$rc" > "$dir/done"
    fi
    echo "$condition seed $seed: exit $rc"
}
pending=()
for job in "${jobs[@]}"; do
    set -- $job
    [ -e "$out/$1-$2/done" ] || pending+=("$job")
done
i=0
while [ $i -lt ${#pending[@]} ]; do
    one ${pending[$i]} 0 &
    if [ $((i + 1)) -lt ${#pending[@]} ]; then
        one ${pending[$((i + 1))]} 1 &
    fi
    wait
    i=$((i + 2))
done
