#!/usr/bin/env bash
# SAC update throughput side by side with the PyTorch peer, in one run, on one core.
# Usage (from the repository root): bash reports/bench/sac.sh [PEERS_DIR] [VENV]
#   PEERS_DIR: the folder holding gnn_sac_update.py
#   VENV:      a Python venv with torch (the peer's figures were taken with torch 2.15)
# Prints `name value unit` lines; '#' lines are details. Each network is measured twice,
# alternating peer and ours, so a change in machine load shows as disagreeing repeats.
set -euo pipefail
PEERS="${1:-../shared/peers}"
VENV="${2:-$HOME/.cache/peers-venv}"
BIN="${CARGO_TARGET_DIR:-target}/release"
cargo build --release --quiet
echo "# host: $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //'), loadavg $(cut -d' ' -f1-3 /proc/loadavg)"
for arch in gn rn flat; do
  case $arch in gn) n=40 ;; rn) n=80 ;; *) n=400 ;; esac
  for repeat in 1 2; do
    if [ -x "$VENV/bin/python" ] && [ -f "$PEERS/gnn_sac_update.py" ]; then
      taskset -c 0 "$VENV/bin/python" "$PEERS/gnn_sac_update.py" --archs $arch --styles vec \
        --updates $n --repeats 1 --act-fwd 2000 2>&1 | grep -v '^#' || true
    fi
    taskset -c 0 "$BIN/autotelic" bench sac --arch $arch --seconds 6
  done
done
echo "# the paper's semantic networks (all 15 block features on the edges, node width 3x):"
taskset -c 0 "$BIN/autotelic" bench sac --arch gn,rn,in,ds,flat --edge-features all --node-factor 3 --seconds 6
echo "# policy rollouts (world + batch-1 actor forward per control step):"
taskset -c 0 "$BIN/autotelic" bench rollout --arch gn,rn,flat --episodes 10
