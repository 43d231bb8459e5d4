#!/usr/bin/env bash
# Where the time goes: perf samples (cpu-clock, 999 Hz, DWARF call graphs) of one thread of
# `autotelic bench sac` (GN and RN, the PyTorch peer's networks and the paper's semantic ones)
# and of `autotelic bench replay` on a demo trace, each pinned to one core.
# Usage (from the repository root, after `cargo build --release`):
#   bash reports/bench/profile.sh [OUT_DIR [CORE]]     (default: a temporary folder, core 0)
# Prints, per workload, the functions holding at least 1% of the samples by themselves (self)
# and with what they call (children); the perf data stay in OUT_DIR.
set -euo pipefail
BIN="${CARGO_TARGET_DIR:-target}/release"
out="${1:-$(mktemp -d)}"
core="${2:-0}"
mkdir -p "$out"
echo "# host: $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //'), loadavg $(cut -d' ' -f1-3 /proc/loadavg)"
record() {
  local name=$1
  shift
  taskset -c "$core" perf record -q -e cpu-clock -F 999 --call-graph dwarf,32768 \
    -o "$out/$name.data" -- "$@" > "$out/$name.out" 2>&1
  echo "## $name: $*"
  grep -v '^#' "$out/$name.out" | tail -n 3
  echo "### self"
  perf report -i "$out/$name.data" --no-children --sort symbol --percent-limit 1 --stdio \
    -g none 2> /dev/null | grep -v '^#' | grep -v '^$' | sed -n 1,40p
  echo "### with callees"
  perf report -i "$out/$name.data" --children --sort symbol --percent-limit 3 --stdio \
    -g none 2> /dev/null | grep -v '^#' | grep -E 'autotelic::|gemm|rapier|blake3' | sed -n 1,40p
}
record sac-gn "$BIN/autotelic" bench sac --arch gn --seconds 8
record sac-rn "$BIN/autotelic" bench sac --arch rn --seconds 8
record sac-gn-paper "$BIN/autotelic" bench sac --arch gn --edge-features all --node-factor 3 --seconds 8
record sac-rn-paper "$BIN/autotelic" bench sac --arch rn --edge-features all --node-factor 3 --seconds 8
"$BIN/autotelic" demo --class all --episodes 4 --seed 3 --out "$out/replay.mcap" --quiet > /dev/null
record replay "$BIN/autotelic" bench replay "$out/replay.mcap"
record world "$BIN/autotelic" bench world --steps 100000 --repeat 1
