#!/usr/bin/env bash
# Parallel work on this machine's cores: training with 1 and 2 workers, and autotelic-report
# with --jobs 1 and 2, each pair in one run, one after the other (nothing else running).
# Usage (from the repository root): bash reports/bench/parallel.sh [CONFIG]
#   CONFIG: the training configuration of `bench train` (default configs/s-rn.toml).
#   BEFORE_BIN and BEFORE_REPORT (environment, optional): an older build's `autotelic` and
#   `autotelic-report`; the report figures are then measured for both builds, alternating, on
#   the same episodes as the older build records them (an older build may write another
#   world hash, which it alone can read), and training is left out (SKIP_TRAIN=1 leaves it
#   out too). REPEATS (environment, default 2): rounds of the report pair; each round prints
#   its --jobs 1 over --jobs 2 time, and the last line is their median.
# Prints `name value unit` lines; '#' lines are details.
set -euo pipefail
BIN="${CARGO_TARGET_DIR:-target}/release"
CONFIG="${1:-configs/s-rn.toml}"
cargo build --release --quiet
echo "# host: $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //'), loadavg $(cut -d' ' -f1-3 /proc/loadavg)"
# --serial-step: each update's step on the main thread, as before it ran on the workers'
# threads (the same bytes); the two alternate.
if [ -z "${BEFORE_REPORT:-}" ] && [ -z "${SKIP_TRAIN:-}" ]; then
  for repeat in 1 2; do
    "$BIN/autotelic" bench train --config "$CONFIG" --workers 1,2 --cycles 4 --serial-step
    "$BIN/autotelic" bench train --config "$CONFIG" --workers 1,2 --cycles 4
  done
fi
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
# 11 classes x 91 goals = 1,001 scripted episodes of 200 steps.
"${BEFORE_BIN:-$BIN/autotelic}" demo --class all --episodes 91 --seed 5 --out "$work/demo.mcap" --quiet > /dev/null
reports=("$BIN/autotelic-report")
[ -n "${BEFORE_REPORT:-}" ] && reports=("$BEFORE_REPORT" "$BIN/autotelic-report")
ratios=()
for ((repeat = 1; repeat <= ${REPEATS:-2}; repeat++)); do
  for report in "${reports[@]}"; do
    secs=()
    for jobs in 1 2; do
      start=$(date +%s.%N)
      "$report" "$work/demo.mcap" --out "$work/report-$jobs" --rerun off --quiet --jobs "$jobs" > /dev/null
      end=$(date +%s.%N)
      secs+=("$(awk -v a="$start" -v b="$end" 'BEGIN { printf "%.2f", b - a }')")
      echo "# $(basename "$report") --jobs $jobs: ${secs[-1]} s"
      if [ "$report" = "${reports[-1]}" ]; then
        echo "report_secs_jobs$jobs ${secs[-1]} s"
      fi
    done
    if [ "$report" = "${reports[-1]}" ]; then
      ratio=$(awk -v a="${secs[0]}" -v b="${secs[1]}" 'BEGIN { printf "%.3f", a / b }')
      ratios+=("$ratio")
      echo "report_jobs2_speedup $ratio ratio"
    fi
  done
done
median=$(printf '%s\n' "${ratios[@]}" | sort -g | awk '{ v[NR] = $1 } END { print (NR % 2) ? v[(NR + 1) / 2] : (v[NR / 2] + v[NR / 2 + 1]) / 2 }')
echo "report_jobs2_speedup_median $median ratio"

