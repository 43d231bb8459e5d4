//! `autotelic train` launched by `mpirun` or `srun` (the `mpi` feature): one run over every
//! rank of the job (docs/cluster.md). Rank 0 writes the run directory and shows progress; the
//! others train silently. A rank that fails prints its error with its rank and stops the
//! whole job (`MPI_Abort` with the error's exit code), so no rank waits for it.

use std::path::{Path, PathBuf};

use super::train::Overrides;
use super::Error;
use crate::learn::train::mpi::MpiRuntime;
use crate::learn::train::session::{Progress, Silent};

/// Environment variables a launcher sets in every process it starts: Open MPI's `mpirun`,
/// PMIx (Open MPI 5, SLURM's `srun --mpi=pmix`), PMI (MPICH's Hydra, `srun --mpi=pmi2`).
pub const LAUNCHER_VARIABLES: [&str; 4] =
    ["OMPI_COMM_WORLD_SIZE", "PMIX_RANK", "PMI_RANK", "PMI_SIZE"];

/// MPI, initialised, when this process was started by an MPI launcher; `None` when it was
/// not (then it trains alone, as the default build).
pub fn launched() -> Result<Option<MpiRuntime>, Error> {
    if !LAUNCHER_VARIABLES
        .iter()
        .any(|v| std::env::var_os(v).is_some())
    {
        return Ok(None);
    }
    MpiRuntime::initialize().map(Some).ok_or_else(|| {
        Error::Failed("an MPI launcher started this process, but MPI did not initialise".into())
    })
}

/// What one rank runs: a fresh run (`resume` is `None`) or a resumed one.
pub struct RankRun<'a> {
    pub config: Option<&'a Path>,
    pub overrides: &'a Overrides,
    pub seed: u64,
    pub out: &'a Path,
    pub resume: Option<&'a Path>,
    pub command: &'a str,
}

/// Runs `run` on this rank; rank 0's `progress` shows it. Returns the trace's path.
pub fn train(
    runtime: &MpiRuntime,
    run: &RankRun<'_>,
    progress: &mut dyn Progress,
) -> Result<PathBuf, Error> {
    let collective = Box::new(runtime.collective());
    let mut silent = Silent;
    let progress: &mut dyn Progress = if runtime.rank() == 0 {
        progress
    } else {
        &mut silent
    };
    match run.resume {
        Some(dir) => super::train::resume_with(dir, run.overrides.epochs, progress, collective),
        None => super::train::start_with(
            run.config,
            run.overrides,
            run.seed,
            run.out,
            run.command,
            progress,
            collective,
        ),
    }
}
