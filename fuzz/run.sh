#!/usr/bin/env bash
# Runs the fuzz targets, each for SECS seconds (default 1200), two at a time (one per core),
# then minimises each corpus in place. Logs go to fuzz/logs/ (not committed); the final stats
# line of each log is what reports/fuzz.md quotes.
#
#   bash fuzz/run.sh [SECS] [TARGET...]
#
# Needs the nightly toolchain and cargo-fuzz:
#   rustup toolchain install nightly && cargo install cargo-fuzz
# Limits: no input may take over a second (-timeout=1), the process may not pass 1 GiB of
# resident memory (-rss_limit_mb) and no single allocation may pass 256 MiB (-malloc_limit_mb).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
SECS="${1:-1200}"
shift || true
TARGETS=("$@")
[ ${#TARGETS[@]} -gt 0 ] || TARGETS=(trace_reader config_toml replay_mutated checkpoint)
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/autotelic-fuzz-target}"
mkdir -p fuzz/logs
# The largest seed (a 36 KB trace, a 4 KB state document) with room to grow.
max_len() {
  case "$1" in
    trace_reader) echo 131072 ;;
    checkpoint) echo 16384 ;;
    *) echo 8192 ;;
  esac
}
cargo +nightly fuzz build -O
run() {
  local t="$1"
  mkdir -p "fuzz/corpus/$t"
  cargo +nightly fuzz run -O "$t" "fuzz/corpus/$t" -- \
    -max_total_time="$SECS" -timeout=1 -rss_limit_mb=1024 -malloc_limit_mb=256 \
    -max_len="$(max_len "$t")" -print_final_stats=1 >"fuzz/logs/$t.log" 2>&1 &&
    echo "$t: no crash" || echo "$t: exit $? (a crash: see fuzz/artifacts/$t/ and the log)"
}
i=0
for t in "${TARGETS[@]}"; do
  run "$t" &
  i=$((i + 1))
  if [ $((i % 2)) -eq 0 ]; then wait; fi
done
wait
for t in "${TARGETS[@]}"; do
  cargo +nightly fuzz cmin -O "$t" "fuzz/corpus/$t" -- -timeout=1 -rss_limit_mb=1024 \
    -max_len="$(max_len "$t")" >"fuzz/logs/$t.cmin.log" 2>&1 || echo "$t: cmin failed"
  echo "$t: $(ls "fuzz/corpus/$t" | wc -l) inputs, $(du -sh "fuzz/corpus/$t" | cut -f1)"
  grep -E "^stat::number_of_executed_units|^stat::peak_rss_mb|#[0-9]+.*(DONE|pulse)" "fuzz/logs/$t.log" | tail -3
done
