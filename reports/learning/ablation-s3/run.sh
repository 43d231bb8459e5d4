#!/usr/bin/env bash
# The S-RN 3-block study: every condition (a config here) x seeds 0 1 2, 30 minutes of one
# core each, two runs at a time. Run from the repository root after `cargo build --release`:
#
#   bash reports/learning/ablation-s3/run.sh [OUT]      (OUT default: runs/ablation-s3)
#
# The budget is CPU time (`ulimit -t`, SIGXCPU at the limit), each run pinned to one core by
# taskset, so other work on the machine slows a run's clock but not what it gets to compute;
# a wall-clock timeout of twice the budget is only a safety net. A run is done when
# OUT/<condition>-<seed>/done exists; a run that was cut short (the machine stopped, or the
# safety net fired) is started again from nothing, so each done run had its whole budget.
# Then compare, with the paper's defaults as the reference:
#
#   autotelic-report OUT/*/trace.mcap --reference "S-RN paper" --out reports/learning/ablation-s3/comparison
set -uo pipefail
cd "$(dirname "$0")/../../.."
# BIN: the binary (default: the release build); keep one binary for the whole study.
bin="${BIN:-${CARGO_TARGET_DIR:-target}/release/autotelic}"
out="${1:-runs/ablation-s3}"
budget_cpu_secs="${BUDGET_SECS:-1800}"
if [ ! -x "$bin" ]; then
    echo "run.sh: $bin not found; run 'cargo build --release' first (or set CARGO_TARGET_DIR)" >&2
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
    (
        ulimit -S -t "$budget_cpu_secs"
        exec timeout $((2 * budget_cpu_secs)) taskset -c "$3" "$bin" train --quiet \
            --config "reports/learning/ablation-s3/$condition.toml" --seed "$seed" --out "$dir"
    ) > "$out/$condition-$seed.log" 2>&1
    local rc=$?
    # 152 = 128 + SIGXCPU: the CPU budget is spent, the expected end.
    if [ "$rc" -eq 152 ] || [ "$rc" -eq 0 ]; then
        echo "budget cpu_secs=$budget_cpu_secs wall_secs=$(($(date +%s) - started)) exit=$rc" > "$dir/done"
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
