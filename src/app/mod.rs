//! Stage 6, the commands as library functions. Each takes its options and a [`Progress`], does
//! the whole job (reading, replaying, training, writing files) and returns a typed result or an
//! [`Error`]. The binaries parse arguments, show progress and call [`exit_code`], the one place
//! where a result becomes an exit code.
//!
//! | command | function |
//! | --- | --- |
//! | `autotelic-report TRACE...` | [`report::report`] (one trace: [`report::verify_trace`]) |
//! | `autotelic-report diagnose TRACE...` | [`diagnose::diagnose`] |
//! | `autotelic demo` | [`demo::demo`] |
//! | `autotelic train` | [`train::start`], [`train::resume`]; under `mpirun` (feature `mpi`) `cluster::train` |
//! | `autotelic bench world / replay / sac / rollout / random-policy` | [`bench`] |
//! | `autotelic nets` | [`crate::learn::agent::parameter_table`] |
//!
//! May use: every stage before it.

pub mod bench;
#[cfg(feature = "mpi")]
pub mod cluster;
pub mod console;
pub mod demo;
pub mod diagnose;
mod error;
pub mod report;
pub mod train;

pub use error::{exit_code, Completion, Error};

use crate::sim::goals::GoalKind;
use crate::sim::world::WorldConfig;

/// What a long command shows while it works, and the lines it prints. Methods take `&self`
/// because replay threads advance the count; an implementation shares its state safely.
pub trait Progress: Sync {
    /// A stretch of work begins: what is done (`replaying`), and how many episodes when known.
    fn begin(&self, _what: &str, _total: Option<u64>) {}
    /// `n` more episodes done.
    fn advance(&self, _n: u64) {}
    /// The stretch is over (a bar clears itself before the results are printed).
    fn end(&self) {}
    /// A line of the command's output, for standard output.
    fn say(&self, _line: &str) {}
    /// A problem that leaves the result and the exit code as they are (a failure case that
    /// could not be drawn), for standard error.
    fn warn(&self, _line: &str) {}
    /// An error that stops part of the work, reported when it happens; the command goes on,
    /// and the error counts in its exit code ([`Completion::fail`]).
    fn error(&self, _error: &Error) {}
}

/// Shows and prints nothing (tests, library callers).
pub struct Silent;
impl Progress for Silent {}

/// The default world with `n_blocks` blocks for `kind` goals, or the usage error: semantic
/// goals need 2..=6 blocks (they relate pairs), continuous goals 1..=6 (a target per block).
pub fn world_for(kind: GoalKind, n_blocks: usize) -> Result<WorldConfig, Error> {
    if kind == GoalKind::Semantic && !(2..=6).contains(&n_blocks) {
        return Err(Error::Usage(format!(
            "number of blocks {n_blocks} is outside 2..=6 (semantic goals relate pairs of blocks)"
        )));
    }
    let config = WorldConfig {
        n_blocks,
        ..WorldConfig::default()
    };
    config
        .validate()
        .map(|_| config)
        .map_err(|e| Error::Usage(e.to_string()))
}

/// The replay threads: `jobs`, or all cores.
pub fn thread_pool(jobs: Option<usize>) -> Result<rayon::ThreadPool, Error> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(jobs.unwrap_or(0))
        .build()
        .map_err(|e| Error::Failed(format!("replay threads: {e}")))
}

/// Refuses, before any work, an output directory that cannot be written: it is created if
/// absent (with its parents), then a probe file is written into it and removed. A path that
/// is a file, a read-only file system, a directory without write permission or one that
/// cannot be created are each an error naming the directory (exit 1).
pub fn check_output_dir(dir: &std::path::Path) -> Result<(), Error> {
    crate::learn::train::session::check_writable_dir(dir).map_err(|source| Error::Write {
        path: dir.to_path_buf(),
        source,
    })
}

/// Writes each (file name, contents) into `dir` (created if needed) and says the last one.
pub fn write_files(
    dir: &std::path::Path,
    files: &[(&str, String)],
    progress: &dyn Progress,
) -> Result<(), Error> {
    std::fs::create_dir_all(dir).map_err(|e| Error::write(dir, e))?;
    for (name, text) in files {
        std::fs::write(dir.join(name), text).map_err(|e| Error::write(dir, e))?;
    }
    if let Some((name, _)) = files.last() {
        progress.say(&format!("wrote {}", dir.join(name).display()));
    }
    Ok(())
}
