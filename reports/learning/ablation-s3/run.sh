#!/usr/bin/env bash
# The S-RN 3-block study: every condition (a config here, listed in `conditions`) x seeds
# 0 1 2, 30 minutes of one core each, two runs at a time and nothing else on the machine.
# Run from the repository root after `cargo build --release`:
#
#   bash reports/learning/ablation-s3/run.sh train [OUT [SEED...]]   (default: runs/ablation-s3, seeds 0 1 2)
#   bash reports/learning/ablation-s3/run.sh verify [OUT]
#   bash reports/learning/ablation-s3/run.sh one OUT CONDITION SEED CORE   (one run, pinned to CORE)
#   autotelic-report compare reports/learning/ablation-s3/runs/*.json --reference "S-RN paper" \
#       --out reports/learning/ablation-s3/comparison
#
# The study runner, its pairing (seed s starts at condition 2s mod 5; the fifth run of a seed
# runs alone), its budget and its records are those of ../study.sh, which says them in full.
set -uo pipefail
cd "$(dirname "$0")/../../.." || exit 1
exec bash reports/learning/study.sh reports/learning/ablation-s3 "$@"
