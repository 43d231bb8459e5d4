#!/usr/bin/env bash
# What two cores of this machine lose to each other: one copy of a single-thread workload
# alone on core 0, then two copies at once, one on each core (alternating, twice). Work that
# splits perfectly over two workers cannot beat 2 x (together / alone): the ceiling of
# `train --workers 2` and `autotelic-report --jobs 2` against one, whatever the code does
# (shared caches and memory bandwidth, or a host that backs the two virtual CPUs with one
# physical core).
# Usage (from the repository root, after `cargo build --release`, nothing else running):
#   bash reports/bench/contention.sh [BIN]      (default: the release build of autotelic)
# Prints `name value unit` lines; '#' lines are details.
set -euo pipefail
BIN="${1:-${CARGO_TARGET_DIR:-target}/release/autotelic}"
echo "# host: $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //'), loadavg $(cut -d' ' -f1-3 /proc/loadavg), binary $(basename "$BIN")"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
# name|figure read|arguments of one single-thread run (its figures are `NAME VALUE UNIT` lines).
workloads=(
  "sac-rn|sac_updates_per_sec_rn|bench sac --arch rn --seconds 6"
  "sac-gn|sac_updates_per_sec_gn|bench sac --arch gn --seconds 6"
  "world|world_steps_per_sec|bench world --steps 60000 --repeat 1"
  "replay|replay_steps_per_sec|bench replay --random-episodes 60 --repeat 1"
)
figure() { grep "^$2 " "$1" | awk '{ print $2 }'; }
for repeat in 1 2; do
  for entry in "${workloads[@]}"; do
    IFS='|' read -r name key command <<< "$entry"
    read -r -a args <<< "$command"
    taskset -c 0 "$BIN" "${args[@]}" > "$work/alone" 2>&1
    taskset -c 0 "$BIN" "${args[@]}" > "$work/a" 2>&1 &
    taskset -c 1 "$BIN" "${args[@]}" > "$work/b" 2>&1 &
    wait
    alone=$(figure "$work/alone" "$key")
    a=$(figure "$work/a" "$key")
    b=$(figure "$work/b" "$key")
    awk -v n="$name" -v r="$repeat" -v x="$alone" -v a="$a" -v b="$b" 'BEGIN {
      printf "# %s run %s: alone %.2f, together %.2f and %.2f per second\n", n, r, x, a, b
      printf "%s_together_over_alone %.3f ratio\n", n, (a + b) / 2 / x
    }'
  done
done
