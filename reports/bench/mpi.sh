#!/usr/bin/env bash
# Training across processes on this machine's two cores, one configuration at a time:
# one process of one worker (pinned to core 0), two MPI ranks of one worker each (one core
# each, `mpirun --bind-to core`) and one process of two worker threads, in turn, REPEATS
# rounds (environment, default 2), for each CONFIG.
# Usage (from the repository root): bash reports/bench/mpi.sh [CONFIG...]
#   CONFIG: training configurations of `bench train` (default configs/s-gn.toml configs/s-rn.toml).
#   CYCLES (environment, default 4): cycles per timed run; the first is not timed.
#   BIN (environment): an `autotelic` built with `--features mpi` (default: builds one).
# Prints `name value unit` lines as `bench train` does; '#' lines are details. The MPI runs
# add every rank's bytes sent and milliseconds in collective calls per update, and the time
# of one update's gradient chain with the ranks in step.
set -euo pipefail
if [ -z "${BIN:-}" ]; then
  cargo build --release --quiet --features mpi
  BIN="${CARGO_TARGET_DIR:-target}/release/autotelic"
fi
CYCLES="${CYCLES:-4}"
configs=("$@")
[ ${#configs[@]} -eq 0 ] && configs=(configs/s-gn.toml configs/s-rn.toml)
# Root may run mpirun here (containers, CI); harmless otherwise.
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
echo "# host: $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //'), loadavg $(cut -d' ' -f1-3 /proc/loadavg)"
echo "# $(mpirun --version | head -1)"
for ((repeat = 1; repeat <= ${REPEATS:-2}; repeat++)); do
  for config in "${configs[@]}"; do
    echo "# round $repeat, $config: 1 process x 1 worker (core 0)"
    taskset -c 0 "$BIN" bench train --config "$config" --workers 1 --cycles "$CYCLES"
    echo "# round $repeat, $config: 2 MPI ranks x 1 worker (a core each)"
    mpirun -n 2 --bind-to core "$BIN" bench train --config "$config" --workers 1 --cycles "$CYCLES"
    echo "# round $repeat, $config: 1 process x 2 worker threads"
    "$BIN" bench train --config "$config" --workers 2 --cycles "$CYCLES"
  done
done
