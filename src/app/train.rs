//! `autotelic train`: a configuration file (or the default), the command line's overrides, and
//! a run in a directory ([`crate::learn::train::session`]), fresh or resumed.

use std::path::{Path, PathBuf};

use super::Error;
use crate::learn::agent::Arch;
use crate::learn::train::collective::{Collective, SingleProcess};
use crate::learn::train::config::TrainConfig;
use crate::learn::train::session::{self, Progress, TRACE_FILE};

/// Settings the command line may override in a configuration (its options).
#[derive(Clone, Debug, Default, clap::Args)]
pub struct Overrides {
    /// Override: architecture (flat, rn, gn, in, ds).
    #[arg(long)]
    pub arch: Option<Arch>,
    /// Override: epochs.
    #[arg(long)]
    pub epochs: Option<u32>,
    /// Override: cycles per epoch.
    #[arg(long = "cycles", value_name = "N")]
    pub cycles_per_epoch: Option<u32>,
    /// Override: updates per cycle.
    #[arg(long = "updates", value_name = "N")]
    pub updates_per_cycle: Option<u32>,
    /// Override: evaluation goals per class.
    #[arg(long = "eval-goals", value_name = "N")]
    pub eval_goals_per_class: Option<usize>,
    /// Override: blocks.
    #[arg(long)]
    pub n_blocks: Option<usize>,
    /// Override: worker threads (gradients summed over them before each step).
    #[arg(long)]
    pub workers: Option<usize>,
}

impl Overrides {
    /// `config` with these settings in place.
    pub fn apply(&self, mut config: TrainConfig) -> TrainConfig {
        if let Some(v) = self.arch {
            config.arch = v;
        }
        if let Some(v) = self.epochs {
            config.epochs = v;
        }
        if let Some(v) = self.cycles_per_epoch {
            config.cycles_per_epoch = v;
        }
        if let Some(v) = self.updates_per_cycle {
            config.updates_per_cycle = v;
        }
        if let Some(v) = self.eval_goals_per_class {
            config.eval_goals_per_class = v;
        }
        if let Some(v) = self.n_blocks {
            config.n_blocks = v;
        }
        if let Some(v) = self.workers {
            config.workers = v;
        }
        config
    }
}

/// The configuration in the TOML file at `path`, or the default without one.
pub fn load_config(path: Option<&Path>) -> Result<TrainConfig, Error> {
    let Some(path) = path else {
        return Ok(TrainConfig::default());
    };
    let text = std::fs::read_to_string(path).map_err(|source| Error::Read {
        path: path.to_path_buf(),
        source,
    })?;
    Ok(TrainConfig::from_toml(&text, &path.display().to_string())?)
}

/// A fresh run: the configuration at `config` (or the default) with `overrides`, `seed`, into
/// `out`; `command` is recorded in the trace. Returns the trace's path. An override that makes
/// the configuration invalid is a usage error.
pub fn start(
    config: Option<&Path>,
    overrides: &Overrides,
    seed: u64,
    out: &Path,
    command: &str,
    progress: &mut dyn Progress,
) -> Result<PathBuf, Error> {
    start_with(
        config,
        overrides,
        seed,
        out,
        command,
        progress,
        Box::new(SingleProcess),
    )
}

/// [`start`] as one process of several (MPI ranks): `overrides.workers` is the workers of
/// each process, and rank 0 writes the run's files.
pub fn start_with(
    config: Option<&Path>,
    overrides: &Overrides,
    seed: u64,
    out: &Path,
    command: &str,
    progress: &mut dyn Progress,
    collective: Box<dyn Collective>,
) -> Result<PathBuf, Error> {
    let config = overrides.apply(load_config(config)?);
    config
        .validate("command line")
        .map_err(|e| Error::Usage(e.to_string()))?;
    session::start_with(config, seed, out, command, progress, collective).map_err(|source| {
        Error::Session {
            dir: out.to_path_buf(),
            source,
        }
    })?;
    Ok(out.join(TRACE_FILE))
}

/// Continues the run in `dir` from its checkpoint, up to `epochs` in all when given. Returns
/// the trace's path.
pub fn resume(
    dir: &Path,
    epochs: Option<u32>,
    progress: &mut dyn Progress,
) -> Result<PathBuf, Error> {
    resume_with(dir, epochs, progress, Box::new(SingleProcess))
}

/// [`resume`] as one process of several: the checkpoint's process count must be this run's.
pub fn resume_with(
    dir: &Path,
    epochs: Option<u32>,
    progress: &mut dyn Progress,
    collective: Box<dyn Collective>,
) -> Result<PathBuf, Error> {
    session::resume_with(dir, epochs, progress, collective).map_err(Error::Resume)?;
    Ok(dir.join(TRACE_FILE))
}
