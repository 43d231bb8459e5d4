#!/usr/bin/env bash
# World and replay throughput, side by side with the MuJoCo peer, in one run.
# Usage (from the repository root): bash reports/bench/run.sh [PEERS_DIR] [VENV]
#   PEERS_DIR: the folder holding sim_bench.py (gymnasium-robotics FetchPickAndPlace-v4)
#   VENV:      a Python venv with gymnasium==1.4.0 gymnasium-robotics==1.4.2 mujoco==3.11.0
# Prints `name value unit` lines; '#' lines are details.
set -euo pipefail
PEERS="${1:-../shared/peers}"
VENV="${2:-$HOME/.cache/peers-venv}"
BIN="${CARGO_TARGET_DIR:-target}/release"
cargo build --release --quiet
echo "# host: $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //'), loadavg $(cut -d' ' -f1-3 /proc/loadavg)"
# One thread each, one after the other.
taskset -c 0 "$BIN/autotelic" bench world --steps 100000 --repeat 3
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
"$BIN/autotelic" demo --class all --episodes 4 --seed 3 --out "$work/replay.mcap" --quiet > /dev/null
taskset -c 0 "$BIN/autotelic" bench replay "$work/replay.mcap"
if [ -x "$VENV/bin/python" ] && [ -f "$PEERS/sim_bench.py" ]; then
  taskset -c 0 "$VENV/bin/python" "$PEERS/sim_bench.py" --steps 5000 --mjsteps 50000 2>&1 | grep -v -e AdroitHand || true
else
  echo "# peer skipped: no $VENV/bin/python or $PEERS/sim_bench.py"
fi
