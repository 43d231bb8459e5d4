#!/usr/bin/env bash
# SAC update throughput side by side with the PyTorch peer, in one run, on one core.
# Usage (from the repository root): bash reports/bench/sac.sh [VENV [CORE]]
#   VENV: a Python venv with peers/requirements-sac.txt installed (torch 2.15.0), default
#         $HOME/.cache/autotelic-peers-venv; see peers/README.md. Without it the peer
#         (peers/sac_update.py) is skipped.
#   CORE: the core both are pinned to (default 0).
# Prints `name value unit` lines; '#' lines are details. Each network is measured twice,
# alternating peer and ours, so a change in machine load shows as disagreeing repeats: first
# the peer's networks (block positions on the edges, node width 2x, single MLPs), then the
# paper's semantic ones (all 15 block features on the edges, node width 3x, RN and DS stacked).
set -euo pipefail
PEERS="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)/peers"
VENV="${1:-$HOME/.cache/autotelic-peers-venv}"
CORE="${2:-0}"
BIN="${CARGO_TARGET_DIR:-target}/release"
cargo build --release --quiet
echo "# host: $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //'), loadavg $(cut -d' ' -f1-3 /proc/loadavg)"
[ -x "$VENV/bin/python" ] || echo "# peer skipped: no $VENV/bin/python (set-up: peers/README.md)"
# side_by_side ARCH PEER_UPDATES PEER_ACTOR_FORWARDS [OPTIONS...]: peer, ours, peer, ours.
side_by_side() {
  local arch=$1 updates=$2 forwards=$3
  shift 3
  local peer_opts=() our_opts=()
  for o in "$@"; do
    case $o in
      --stacked) peer_opts+=(--stacked) our_opts+=(--stacked-mlp) ;;
      *) peer_opts+=("$o") our_opts+=("$o") ;;
    esac
  done
  for repeat in 1 2; do
    if [ -x "$VENV/bin/python" ]; then
      taskset -c "$CORE" "$VENV/bin/python" "$PEERS/sac_update.py" --archs "$arch" \
        --updates "$updates" --repeats 1 --act-fwd "$forwards" "${peer_opts[@]}" 2>&1 |
        grep -v '^# torch' || true
    fi
    taskset -c "$CORE" "$BIN/autotelic" bench sac --arch "$arch" --seconds 6 "${our_opts[@]}"
  done
}
for arch in gn rn flat; do
  case $arch in gn) n=40 ;; rn) n=80 ;; *) n=400 ;; esac
  side_by_side $arch $n 2000
done
echo "# the paper's semantic networks (all 15 block features on the edges, node width 3x, RN and DS stacked):"
for arch in gn rn in ds flat; do
  case $arch in gn | in) n=10 ;; rn) n=30 ;; ds) n=40 ;; *) n=400 ;; esac
  side_by_side $arch $n 1000 --edge-features all --node-factor 3 --stacked
done
echo "# policy rollouts (world + batch-1 actor forward per control step):"
taskset -c "$CORE" "$BIN/autotelic" bench rollout --arch gn,rn,flat --episodes 10
