#!/usr/bin/env bash
# The S-RN 3-block study: every condition (a config here) x seeds 0 1 2, 30 minutes each on
# one core, two runs at a time. Run from the repository root after `cargo build --release`:
#
#   bash reports/learning/ablation-s3/run.sh [OUT]      (OUT default: runs/ablation-s3)
#
# A run is done when OUT/<condition>-<seed>/done exists; a run that was cut short (the
# machine stopped) is started again from nothing, so each done run had its whole 30 minutes
# of one core. Then compare, with the paper's defaults as the reference:
#
#   autotelic-report OUT/*/trace.mcap --reference "S-RN paper" --out reports/learning/ablation-s3/comparison
set -uo pipefail
cd "$(dirname "$0")/../../.."
bin="${CARGO_TARGET_DIR:-target}/release/autotelic"
out="${1:-runs/ablation-s3}"
budget_secs="${BUDGET_SECS:-1800}"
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
    # taskset keeps each run on one core, so two runs do not share one.
    timeout "$budget_secs" taskset -c "$3" "$bin" train --quiet \
        --config "reports/learning/ablation-s3/$condition.toml" --seed "$seed" --out "$dir" \
        > "$out/$condition-$seed.log" 2>&1
    local rc=$?
    # 124: stopped by its time budget, the expected end.
    if [ "$rc" -eq 124 ] || [ "$rc" -eq 0 ]; then
        touch "$dir/done"
    fi
    echo "$condition seed $seed: exit $rc"
}
i=0
while [ $i -lt ${#jobs[@]} ]; do
    one ${jobs[$i]} 0 &
    if [ $((i + 1)) -lt ${#jobs[@]} ]; then
        one ${jobs[$((i + 1))]} 1 &
    fi
    wait
    i=$((i + 2))
done
