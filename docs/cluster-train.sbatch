#!/usr/bin/env bash
# One training run of the paper's protocol under SLURM: 24 MPI ranks of one worker each (the
# paper's 24 workers), on one node or spread over several. Submit it again (or let
# --dependency chain it) after the time limit: it resumes from the last checkpoint.
#
#   sbatch --export=ALL,CONFIG=configs/s-gn.toml,SEED=0,RUN=runs/s-gn-0 docs/cluster-train.sbatch
#
# RUN must be on a file system rank 0 can write (the run directory: trace.mcap,
# checkpoint.safetensors, metrics.csv, config.toml). Only rank 0 writes it; the other ranks
# need not see it. The binary must be built with `cargo build --release --features mpi`
# against the MPI library the cluster provides (`module load openmpi` or similar first).
#SBATCH --job-name=autotelic-train
#SBATCH --ntasks=24
#SBATCH --cpus-per-task=1
#SBATCH --time=24:00:00
#SBATCH --output=%x-%j.out
# SIGTERM two minutes before the limit; the run is killed anyway, but an epoch's checkpoint is
# written atomically, so at most the epoch in progress is lost and redone on resume.
#SBATCH --signal=TERM@120
set -euo pipefail
: "${CONFIG:?set CONFIG, for example configs/s-gn.toml}"
: "${RUN:?set RUN, the run directory}"
SEED="${SEED:-0}"
BIN="${BIN:-target/release/autotelic}"
WORKERS="${SLURM_CPUS_PER_TASK:-1}"
# srun starts the ranks through PMIx (or PMI-2: --mpi=pmi2); `mpirun "$BIN" ...` inside the
# allocation works as well with Open MPI, which reads the allocation from SLURM.
if [ -f "$RUN/checkpoint.safetensors" ]; then
  srun --mpi=pmix "$BIN" train --resume "$RUN" --quiet
else
  srun --mpi=pmix "$BIN" train --config "$CONFIG" --seed "$SEED" --workers "$WORKERS" --out "$RUN" --quiet
fi
