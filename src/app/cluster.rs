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
    let runtime = MpiRuntime::initialize().ok_or_else(|| {
        Error::Failed("an MPI launcher started this process, but MPI did not initialise".into())
    })?;
    // A launcher of several processes and an MPI of one (a binary built against another MPI
    // than the launcher's): every process would train alone into the same directory.
    let launched_size = ["OMPI_COMM_WORLD_SIZE", "PMI_SIZE"]
        .iter()
        .find_map(|v| std::env::var(v).ok()?.parse::<usize>().ok());
    if let Some(n) = launched_size.filter(|&n| n > 1 && runtime.size() == 1) {
        return Err(Error::Failed(format!(
            "the launcher started {n} processes, but MPI sees 1: this binary was built against \
             another MPI library than the launcher's (rebuild with `cargo build --release \
             --features mpi` against the MPI you run with)"
        )));
    }
    Ok(Some(runtime))
}

/// Ends a rank's command: a rank that failed, of several, prints its error with its rank and
/// stops the whole job with the error's exit code; one process returns as without MPI.
pub fn end_rank<T>(runtime: &MpiRuntime, result: Result<T, Error>) -> Result<T, Error> {
    match result {
        Err(e) if runtime.size() > 1 => {
            let result: Result<super::Completion, Error> = Err(e);
            let program = format!("autotelic (rank {} of {})", runtime.rank(), runtime.size());
            super::console::print_error(&program, &result);
            runtime.abort(i32::from(super::exit_code(&result)))
        }
        other => other,
    }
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
