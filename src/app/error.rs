//! What a command came to, and [`exit_code`]: the one place where it becomes an exit code.
//!
//! | code | meaning |
//! | --- | --- |
//! | 0 | done; for a report, every episode replayed bit-exactly and nothing was lost |
//! | 1 | error: a file missing, unreadable, of the wrong kind or not writable, a run that failed |
//! | 2 | usage: arguments that cannot work |
//! | 3 | finished with loss: a replay diverged, a trace was cut short, a CRC failed, a trace was still being written |
//! | 4 | out of space: a disk filled (or a file-size limit was reached) while writing; what was written before stays readable (a trace up to its last complete episode, the last checkpoint): free space, then resume |
//!
//! A trace that ends in 1 or 3 says why on standard error, one line per problem naming its
//! file, whatever `--quiet` hides: an [`Error`] when it happens (or from `main`), a loss when
//! its trace's verification ends.

use std::path::{Path, PathBuf};

use crate::analysis::replay::ReplayError;
use crate::learn::train::config::ConfigError;
use crate::learn::train::session::SessionError;
use crate::output::plots::PlotError;
use crate::output::tables::TableError;
use crate::output::viz::rrd::RrdError;
use crate::sim::goals::GoalError;
use crate::sim::world::WorldError;
use crate::trace::TraceError;

/// Everything a command can fail with. Each variant that concerns a file names it; the
/// message is one line.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Arguments that cannot work together (exit 2).
    #[error("{0}")]
    Usage(String),
    /// A path given as input that is missing or is not a file.
    #[error("{}: {reason}", path.display())]
    Input { path: PathBuf, reason: &'static str },
    /// Reading an input file's metadata or bytes.
    #[error("{}: {source}", path.display())]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    /// Creating or writing a trace file (the error names it, or the caller adds the path).
    #[error("{0}")]
    TraceFile(#[source] TraceError),
    /// Writing the trace file at `path`.
    #[error("{}{}", named(path, source), trace_out_of_space_hint(source))]
    TraceWrite { path: PathBuf, source: TraceError },
    /// Reading or decoding a trace; damaged bytes ([`Error::is_damage`]) are data loss.
    #[error("{}: {source}", path.display())]
    Trace { path: PathBuf, source: TraceError },
    /// A run file (`run.json`) that cannot be compared.
    #[error("{}: {source}", path.display())]
    RunFile {
        path: PathBuf,
        source: crate::output::run_file::RunFileError,
    },
    /// A trace whose run header does not describe a world this build can rebuild.
    #[error("{}: {source}", path.display())]
    Header { path: PathBuf, source: ReplayError },
    /// Writing an output file or directory.
    #[error("{}: {source}", path.display())]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{0}")]
    Plot(#[from] PlotError),
    #[error("{0}")]
    Table(#[from] TableError),
    /// Sending a trace's failure cases to rerun (a file, a viewer).
    #[error("{}: {source}", path.display())]
    Rerun { path: PathBuf, source: RrdError },
    /// Sending other scenes to rerun (the error names the file or viewer).
    #[error("{0}")]
    Viewer(RrdError),
    /// A training configuration file.
    #[error("{0}")]
    Config(#[from] ConfigError),
    /// Starting a training run in a directory (named once: many of its errors name a file in
    /// it, or the directory itself, already).
    #[error("{}", session_message(dir, source))]
    Session { dir: PathBuf, source: SessionError },
    /// Resuming a training run (the error names the directory or file).
    #[error("{}{}", .0, out_of_space_hint(.0))]
    Resume(#[source] SessionError),
    #[error("{0}")]
    World(#[from] WorldError),
    #[error("{0}")]
    Goal(#[from] GoalError),
    /// Simulating the random-policy baseline.
    #[error("random-policy baseline: {0}")]
    Baseline(#[from] crate::analysis::baseline::BaselineError),
    /// Anything else that went wrong in the work itself, with its context.
    #[error("{0}")]
    Failed(String),
}

impl Error {
    /// A trace error at `path`.
    pub fn trace(path: &Path, source: TraceError) -> Error {
        Error::Trace {
            path: path.to_path_buf(),
            source,
        }
    }

    /// An IO error writing `path`.
    pub fn write(path: &Path, source: std::io::Error) -> Error {
        Error::Write {
            path: path.to_path_buf(),
            source,
        }
    }

    /// A write that failed for want of space: a full disk or quota, or a file-size limit
    /// (exit 4). Found anywhere in the error's chain of causes.
    pub fn is_out_of_space(&self) -> bool {
        out_of_space(self)
    }

    /// Damaged bytes in a trace: a CRC mismatch, or a chunk that does not decompress (a flipped
    /// byte in zstd data often breaks the decompression before the chunk CRC can be checked).
    /// Both are data loss (exit 3), not a file of the wrong kind (exit 1).
    pub fn is_damage(&self) -> bool {
        matches!(
            self,
            Error::Trace {
                source: TraceError::BadCrc { .. }
                    | TraceError::BadChunk { .. }
                    | TraceError::Corrupt { .. }
                    | TraceError::CutBeforeHeader { .. },
                ..
            }
        )
    }
}

/// How a command that ran to its end finished: what decides its exit code besides success.
#[derive(Debug, Default)]
pub struct Completion {
    /// Data was lost or a replay diverged (exit 3 unless something worse happened).
    pub loss: bool,
    /// Errors that stopped part of the work but not the rest (one trace of several, one
    /// output file), each reported through [`super::Progress::error`] when it happened; the
    /// worst decides the exit code.
    pub errors: Vec<Error>,
}

impl Completion {
    /// Nothing lost, nothing failed.
    pub fn clean() -> Completion {
        Completion::default()
    }

    /// Reports `e` now (the command goes on) and keeps it for the exit code.
    pub fn fail(&mut self, e: Error, progress: &dyn super::Progress) {
        progress.error(&e);
        self.errors.push(e);
    }

    /// Folds another part's completion into this one.
    pub fn absorb(&mut self, other: Completion) {
        self.loss |= other.loss;
        self.errors.extend(other.errors);
    }
}

/// Whether an IO error for want of space is among `e` and its causes.
fn out_of_space(e: &(dyn std::error::Error + 'static)) -> bool {
    let mut cause: Option<&(dyn std::error::Error + 'static)> = Some(e);
    while let Some(c) = cause {
        if let Some(io) = c.downcast_ref::<std::io::Error>() {
            use std::io::ErrorKind::*;
            if matches!(io.kind(), StorageFull | QuotaExceeded | FileTooLarge) {
                return true;
            }
        }
        cause = c.source();
    }
    false
}

/// What a trace that ran out of space leaves.
fn trace_out_of_space_hint(source: &TraceError) -> &'static str {
    if out_of_space(source) {
        " (out of space: the trace up to its last complete episode is kept and verifies)"
    } else {
        ""
    }
}

/// What a training run that ran out of space leaves, and how to go on.
fn out_of_space_hint(source: &SessionError) -> &'static str {
    if out_of_space(source) {
        " (out of space: the trace up to its last complete episode and the last checkpoint are \
         kept; free space, then `autotelic train --resume` the run directory)"
    } else {
        ""
    }
}

/// `source`'s message after `path`, unless it names it already.
fn named(path: &Path, source: &TraceError) -> String {
    let (path, message) = (path.display().to_string(), source.to_string());
    if message.starts_with(&path) {
        message
    } else {
        format!("{path}: {message}")
    }
}

/// `source`'s message, after `dir` unless it begins with it.
fn session_message(dir: &Path, source: &SessionError) -> String {
    let (dir, message) = (dir.display().to_string(), source.to_string());
    let hint = out_of_space_hint(source);
    if message.starts_with(&dir) {
        format!("{message}{hint}")
    } else {
        format!("{dir}: {message}{hint}")
    }
}

/// The exit code of a command's result: the documented 0 to 4 (module docs). With several
/// problems the largest code wins, so loss (3) outranks an error (1) of another part.
pub fn exit_code(result: &Result<Completion, Error>) -> u8 {
    let of = |e: &Error| match e {
        Error::Usage(_) => 2,
        e if e.is_out_of_space() => 4,
        e if e.is_damage() => 3,
        _ => 1,
    };
    match result {
        Err(e) => of(e),
        Ok(c) => c
            .errors
            .iter()
            .map(of)
            .chain([if c.loss { 3 } else { 0 }])
            .max()
            .unwrap_or(0),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_training_directory_is_named_once_in_its_errors() {
        let io = |path: &str| SessionError::Io {
            path: path.into(),
            source: std::io::Error::other("Not a directory"),
        };
        let e = Error::Session {
            dir: "blocked/x".into(),
            source: io("blocked/x"),
        };
        assert_eq!(e.to_string(), "blocked/x: Not a directory");
        let e = Error::Session {
            dir: "runs/a".into(),
            source: io("runs/a/trace.mcap"),
        };
        assert_eq!(e.to_string(), "runs/a/trace.mcap: Not a directory");
        let e = Error::Session {
            dir: "runs/a".into(),
            source: SessionError::Train(crate::learn::train::run::TrainError::WorkerPanicked),
        };
        assert_eq!(e.to_string(), "runs/a: a worker thread panicked");
    }

    #[test]
    fn every_documented_code_comes_from_one_mapping() {
        assert_eq!(exit_code(&Ok(Completion::clean())), 0);
        assert_eq!(exit_code(&Err(Error::Usage("x".into()))), 2);
        let missing = Error::Input {
            path: "a.mcap".into(),
            reason: "no such file",
        };
        assert_eq!(missing.to_string(), "a.mcap: no such file");
        assert_eq!(exit_code(&Err(missing)), 1);
        let damaged = Error::trace(
            Path::new("a.mcap"),
            TraceError::BadCrc {
                what: "chunk".into(),
                saved: 1,
                calculated: 2,
            },
        );
        assert!(damaged.is_damage());
        assert_eq!(exit_code(&Err(damaged)), 3);
        let lossy = Completion {
            loss: true,
            errors: vec![Error::Failed("plot".into())],
        };
        assert_eq!(exit_code(&Ok(lossy)), 3, "loss outranks an error");
        let failed = Completion {
            loss: false,
            errors: vec![Error::Failed("plot".into())],
        };
        assert_eq!(exit_code(&Ok(failed)), 1);
    }
}
