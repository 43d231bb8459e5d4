#!/usr/bin/env bash
# SAC update throughput side by side with the PyTorch peer, in one run, on one core.
# Usage (from the repository root): bash reports/bench/sac.sh [VENV]
#   VENV: a Python venv with peers/requirements-sac.txt installed (torch 2.15.0), default
#         $HOME/.cache/autotelic-peers-venv; see peers/README.md. Without it the peer
#         (peers/sac_update.py) is skipped.
# Prints `name value unit` lines; '#' lines are details. Each network is measured twice,
# alternating peer and ours, so a change in machine load shows as disagreeing repeats.
set -euo pipefail
PEERS="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)/peers"
VENV="${1:-$HOME/.cache/autotelic-peers-venv}"
BIN="${CARGO_TARGET_DIR:-target}/release"
peer() {
  if [ -x "$VENV/bin/python" ]; then
    taskset -c 0 "$VENV/bin/python" "$PEERS/sac_update.py" "$@" 2>&1 | grep -v '^#' || true
  fi
}
cargo build --release --quiet
echo "# host: $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //'), loadavg $(cut -d' ' -f1-3 /proc/loadavg)"
[ -x "$VENV/bin/python" ] || echo "# peer skipped: no $VENV/bin/python (set-up: peers/README.md)"
for arch in gn rn flat; do
  case $arch in gn) n=40 ;; rn) n=80 ;; *) n=400 ;; esac
  for repeat in 1 2; do
    peer --archs $arch --updates $n --repeats 1 --act-fwd 2000
    taskset -c 0 "$BIN/autotelic" bench sac --arch $arch --seconds 6
  done
done
echo "# the paper's semantic networks (all 15 block features on the edges, node width 3x):"
for arch in gn rn in ds flat; do
  case $arch in gn | in) n=10 ;; rn) n=30 ;; ds) n=60 ;; *) n=400 ;; esac
  peer --archs $arch --edge-features all --node-factor 3 --updates $n --repeats 1 --act-fwd 1000
done
taskset -c 0 "$BIN/autotelic" bench sac --arch gn,rn,in,ds,flat --edge-features all --node-factor 3 --seconds 6
echo "# policy rollouts (world + batch-1 actor forward per control step):"
taskset -c 0 "$BIN/autotelic" bench rollout --arch gn,rn,flat --episodes 10
