#!/usr/bin/env bash
# Replay at world speed: `bench world` (random actions), then `bench replay` on episodes of
# random actions (the same workload, recorded in memory) and on a scripted demo trace, each
# against stepping the same actions without checks; all on one core, one after the other.
# Usage (from the repository root): bash reports/bench/replay.sh [BEFORE [CORE]]
#   BEFORE: an older `autotelic` binary, measured in the same run for a before-and-after: its
#           `bench replay` on random actions (when it has `--random-episodes`) and on the same
#           demo episodes as it records them (an older build may write another world hash;
#           ours replays its trace too, which shows what reading the older hash costs).
#   CORE:   the core to pin to (default 0).
# Prints `name value unit` lines; '#' lines are details.
set -euo pipefail
BIN="${CARGO_TARGET_DIR:-target}/release"
BEFORE="${1:-}"
CORE="${2:-0}"
cargo build --release --quiet
echo "# host: $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //'), loadavg $(cut -d' ' -f1-3 /proc/loadavg)"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
"$BIN/autotelic" demo --class all --episodes 4 --seed 3 --out "$work/demo.mcap" --quiet > /dev/null
if [ -n "$BEFORE" ]; then
  "$BEFORE" demo --class all --episodes 4 --seed 3 --out "$work/demo-before.mcap" --quiet > /dev/null
fi
for repeat in 1 2; do
  echo "## run $repeat"
  taskset -c "$CORE" "$BIN/autotelic" bench world --steps 50000 --repeat 3
  echo "# random actions:"
  taskset -c "$CORE" "$BIN/autotelic" bench replay --random-episodes 100 --repeat 3
  echo "# demo trace:"
  taskset -c "$CORE" "$BIN/autotelic" bench replay "$work/demo.mcap" --repeat 3
  if [ -n "$BEFORE" ]; then
    if "$BEFORE" bench replay --help | grep -q -- --random-episodes; then
      echo "# random actions, $(basename "$BEFORE"):"
      taskset -c "$CORE" "$BEFORE" bench replay --random-episodes 100 --repeat 3
    fi
    echo "# demo trace as $(basename "$BEFORE") records it, $(basename "$BEFORE"):"
    taskset -c "$CORE" "$BEFORE" bench replay "$work/demo-before.mcap" --repeat 3
    echo "# the same trace, ours:"
    taskset -c "$CORE" "$BIN/autotelic" bench replay "$work/demo-before.mcap" --repeat 3
  fi
done
