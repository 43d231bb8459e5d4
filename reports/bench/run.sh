#!/usr/bin/env bash
# World and replay throughput, side by side with the MuJoCo peer, in one run.
# Usage (from the repository root): bash reports/bench/run.sh [VENV]
#   VENV: a Python venv with peers/requirements-fetch.txt installed (gymnasium 1.4.0,
#         gymnasium-robotics 1.4.2, mujoco 3.11.0), default $HOME/.cache/autotelic-peers-venv;
#         see peers/README.md. Without it the peer (peers/fetch_steps.py) is skipped.
# Prints `name value unit` lines; '#' lines are details.
set -euo pipefail
PEERS="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)/peers"
VENV="${1:-$HOME/.cache/autotelic-peers-venv}"
BIN="${CARGO_TARGET_DIR:-target}/release"
cargo build --release --quiet
echo "# host: $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //'), loadavg $(cut -d' ' -f1-3 /proc/loadavg)"
# One thread each, one after the other.
taskset -c 0 "$BIN/autotelic" bench world --steps 100000 --repeat 3
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
"$BIN/autotelic" demo --class all --episodes 4 --seed 3 --out "$work/replay.mcap" --quiet > /dev/null
taskset -c 0 "$BIN/autotelic" bench replay "$work/replay.mcap"
if [ -x "$VENV/bin/python" ]; then
  # gymnasium-robotics prints a note about the Adroit environments on import; drop it.
  taskset -c 0 "$VENV/bin/python" "$PEERS/fetch_steps.py" --steps 5000 --mjsteps 50000 2>&1 | grep -v -e AdroitHand || true
else
  echo "# peer skipped: no $VENV/bin/python (set-up: peers/README.md)"
fi
