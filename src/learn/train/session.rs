//! A training run in a directory, started fresh or resumed:
//!
//! - `trace.mcap`: the run header, sampled training episodes, every evaluation episode, the
//!   per-epoch metrics (with the curriculum state); flushed at the end of every epoch;
//! - `checkpoint.safetensors`: the whole trainer after the last completed epoch
//!   ([`crate::learn::train::checkpoint`]);
//! - `config.toml`: the configuration; `metrics.csv`: per-epoch success rates and losses;
//! - `timing.csv`: per-epoch wall-clock seconds and throughput, appended as epochs end (a
//!   resumed run appends again the epochs it redoes; the last row of an epoch counts). The only
//!   file of a run that is not a function of its seed, so it is kept out of the trace.
//!
//! Resuming reads the checkpoint, copies the trace's records of the epochs the checkpoint
//! covers into a fresh trace (dropping whatever a killed run wrote after it), replaces the old
//! trace with it and goes on. The resumed trace has the same bytes as a run never stopped.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::learn::train::checkpoint::{self, CheckpointError};
use crate::learn::train::collective::{Collective, SingleProcess, Traffic};
use crate::learn::train::config::TrainConfig;
use crate::learn::train::run::{EpochReport, NotWritten, TrainError, Trainer};
use crate::trace::{pb, TraceError, TraceReader, TraceRecord, TraceWriter};

pub const TRACE_FILE: &str = "trace.mcap";
pub const CHECKPOINT_FILE: &str = "checkpoint.safetensors";
pub const CONFIG_FILE: &str = "config.toml";
pub const METRICS_FILE: &str = "metrics.csv";
pub const TIMING_FILE: &str = "timing.csv";
/// The header of `timing.csv`.
pub const TIMING_HEADER: &str =
    "epoch,collect_secs,update_secs,env_steps_per_sec,updates_per_sec\n";

/// One epoch's row of `timing.csv`.
pub fn timing_row(r: &EpochReport) -> String {
    format!(
        "{},{:.3},{:.3},{:.1},{:.3}\n",
        r.epoch, r.collect_secs, r.update_secs, r.env_steps_per_sec, r.updates_per_sec
    )
}

/// Appends `row` to the run's `timing.csv`, writing the header first into a new file.
fn append_timing(path: &Path, row: &str) -> Result<(), SessionError> {
    use std::io::Write as _;
    let fresh = !path.exists();
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .map_err(io(path))?;
    let text = if fresh {
        format!("{TIMING_HEADER}{row}")
    } else {
        row.to_string()
    };
    f.write_all(text.as_bytes()).map_err(io(path))
}

#[derive(Debug, thiserror::Error)]
pub enum SessionError {
    #[error("{0}")]
    Train(#[from] TrainError),
    #[error("{0}")]
    Checkpoint(#[from] CheckpointError),
    #[error("{0}")]
    Trace(#[from] TraceError),
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: {reason}")]
    Resume { path: PathBuf, reason: String },
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> SessionError + '_ {
    move |source| SessionError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Checks that files can be written in `dir` by creating it if absent (with its parents) and
/// writing and removing a probe file: a read-only or unwritable directory is refused before a
/// run (or a report) begins rather than after its first epoch. Directories it had to create
/// are removed again, so a refusal later in the command leaves nothing behind.
pub fn check_writable_dir(dir: &Path) -> Result<(), std::io::Error> {
    if dir.exists() && !dir.is_dir() {
        return Err(std::io::Error::new(
            std::io::ErrorKind::NotADirectory,
            "exists and is not a directory",
        ));
    }
    // The directories that do not exist yet, deepest first.
    let created: Vec<&Path> = dir
        .ancestors()
        .take_while(|a| !a.as_os_str().is_empty() && !a.exists())
        .collect();
    let probed = (|| {
        std::fs::create_dir_all(dir)?;
        let probe = dir.join(format!(".autotelic-write-probe-{}", std::process::id()));
        std::fs::write(&probe, b"probe")?;
        std::fs::remove_file(&probe)
    })();
    for d in created {
        let _ = std::fs::remove_dir(d);
    }
    probed
}

/// Writes `text` to `path` whole or not at all: into `path.tmp`, then renamed over it, so a
/// full disk or a kill leaves the previous file.
fn write_atomic(path: &Path, text: &str) -> Result<(), SessionError> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    if let Err(e) = std::fs::write(&tmp, text) {
        let _ = std::fs::remove_file(&tmp);
        return Err(io(path)(e));
    }
    std::fs::rename(&tmp, path).map_err(io(path))
}

/// How a run reports progress.
pub trait Progress {
    /// Before the first epoch: epochs already done and in all, cycles per epoch.
    fn begin(&mut self, _epochs_done: u32, _epochs: u32, _cycles: u32) {}
    /// After every cycle.
    fn cycle(&mut self) {}
    /// After every epoch.
    fn epoch(&mut self, _report: &EpochReport) {}
    /// After the last epoch: what this process sent to the others, and the updates it took.
    fn end(&mut self, _traffic: &Traffic, _updates: u64) {}
}

/// Reports nothing.
pub struct Silent;
impl Progress for Silent {}

/// A fresh run of `config` with `seed` in `out`.
pub fn start(
    config: TrainConfig,
    seed: u64,
    out: &Path,
    command: &str,
    progress: &mut dyn Progress,
) -> Result<(), SessionError> {
    start_with(
        config,
        seed,
        out,
        command,
        progress,
        Box::new(SingleProcess),
    )
}

/// [`start`] as one process of several (`collective`): rank 0 writes the directory's files,
/// the others only train.
pub fn start_with(
    config: TrainConfig,
    seed: u64,
    out: &Path,
    command: &str,
    progress: &mut dyn Progress,
    collective: Box<dyn Collective>,
) -> Result<(), SessionError> {
    let root = collective.rank() == 0;
    let mut writer = None;
    if root {
        check_writable_dir(out).map_err(io(out))?;
        std::fs::create_dir_all(out).map_err(io(out))?;
        // The trace first: its writer takes the file's lock, so a run already writing this
        // directory is refused before anything of it is overwritten, and a second one started
        // while this one runs is refused too.
        writer = Some(TraceWriter::create(out.join(TRACE_FILE))?);
        let config_path = out.join(CONFIG_FILE);
        write_atomic(&config_path, &config.to_toml())?;
        // A fresh run's timings start empty (an earlier run's would be appended to).
        let timing_path = out.join(TIMING_FILE);
        std::fs::write(&timing_path, TIMING_HEADER).map_err(io(&timing_path))?;
    }
    let trainer = Trainer::with_collective(config, seed, collective)?;
    if let Some(w) = writer.as_mut() {
        w.write_header(&trainer.header(command))?;
    }
    run_epochs(trainer, writer, Vec::new(), out, progress)
}

/// Continues the run in `out` from its checkpoint, up to `epochs` in all when given (else the
/// config's).
pub fn resume(
    out: &Path,
    epochs: Option<u32>,
    progress: &mut dyn Progress,
) -> Result<(), SessionError> {
    resume_with(out, epochs, progress, Box::new(SingleProcess))
}

/// [`resume`] as one process of several: rank 0 reads the checkpoint for every process and
/// cuts the trace back; the process count must be the checkpoint's.
pub fn resume_with(
    out: &Path,
    epochs: Option<u32>,
    progress: &mut dyn Progress,
    mut collective: Box<dyn Collective>,
) -> Result<(), SessionError> {
    let ckpt = out.join(CHECKPOINT_FILE);
    // Rank 0 holds the lock of the run's trace from here until the resumed trace replaces it,
    // so no other process starts or resumes this run meanwhile.
    let mut trace_lock = None;
    if collective.rank() == 0 {
        match resumable(out, &ckpt) {
            Ok(lock) => trace_lock = lock,
            Err(e) => {
                if collective.size() > 1 {
                    // The other ranks wait for their share of the checkpoint: an empty one
                    // tells them rank 0 could not read it.
                    collective.scatter_bytes(Some(&mut |_| Vec::new()));
                }
                return Err(e);
            }
        }
    }
    let bytes = checkpoint::read_shared(collective.as_mut(), &ckpt)?;
    let (mut config, seed, done) = checkpoint::peek_bytes(&bytes, &ckpt)?;
    let mut trainer = Trainer::with_collective(config.clone(), seed, collective)?;
    checkpoint::load_bytes(&mut trainer, &bytes, &ckpt)?;
    drop(bytes);
    if let Some(e) = epochs {
        config.epochs = e;
        trainer.config.epochs = e;
    }
    if !trainer.is_root() {
        return run_epochs(trainer, None, Vec::new(), out, progress);
    }
    // Copy the records of the checkpointed epochs into a fresh trace, then replace the old one.
    let trace_path = out.join(TRACE_FILE);
    let fresh_path = out.join("trace.mcap.resume");
    let mut reader = TraceReader::open(&trace_path)?;
    let mut writer = TraceWriter::create(&fresh_path)?;
    writer.write_header(reader.header())?;
    let mut metrics = Vec::new();
    let mut copying = false;
    while let Some(record) = reader.next_record()? {
        match record {
            TraceRecord::Header(_) => {}
            TraceRecord::EpisodeStart(s) => {
                copying = s.epoch < done;
                if copying {
                    writer.start_episode(&s)?;
                }
            }
            TraceRecord::Step(s) if copying => writer.step(&s)?,
            TraceRecord::EpisodeEnd(e) if copying => writer.end_episode(&e)?,
            TraceRecord::EpochMetrics(m) if m.epoch < done => {
                writer.write_metrics(&m)?;
                metrics.push(m);
            }
            _ => {}
        }
    }
    let open = writer.open_episodes();
    // Every epoch ends with its metrics record.
    if !open.is_empty() || metrics.len() as u32 != done {
        return Err(SessionError::Resume {
            path: trace_path,
            reason: format!(
                "the trace does not hold the {done} epochs the checkpoint covers \
                 ({} metrics records, episodes {open:?} incomplete)",
                metrics.len()
            ),
        });
    }
    writer.flush()?;
    std::fs::rename(&fresh_path, &trace_path).map_err(io(&trace_path))?;
    writer.renamed(&trace_path);
    // The resumed trace's writer holds its own lock now; the old file is gone.
    drop(trace_lock);
    let config_path = out.join(CONFIG_FILE);
    write_atomic(&config_path, &config.to_toml())?;
    run_epochs(trainer, Some(writer), metrics, out, progress)
}

/// Refuses, before the checkpoint is read, a run directory that cannot be resumed: missing,
/// without a checkpoint, being trained by another process, or not writable. Returns the
/// trace file holding its exclusive lock (when there is a trace), to keep until the resumed
/// trace replaces it.
fn resumable(out: &Path, ckpt: &Path) -> Result<Option<std::fs::File>, SessionError> {
    // Said plainly rather than as the checkpoint file's "No such file".
    let refuse = |reason: &str| SessionError::Resume {
        path: out.to_path_buf(),
        reason: reason.into(),
    };
    if !out.is_dir() {
        return Err(refuse("no such run directory to resume"));
    }
    if !ckpt.exists() && out.join(TRACE_FILE).exists() {
        return Err(refuse(
            "no checkpoint.safetensors: the run never finished a checkpointed epoch; start it \
             again (the same command without --resume)",
        ));
    }
    check_writable_dir(out).map_err(io(out))?;
    let trace_path = out.join(TRACE_FILE);
    // A missing trace is said by the reader later, with the checkpoint's epochs.
    let Ok(file) = std::fs::File::open(&trace_path) else {
        return Ok(None);
    };
    crate::trace::lock_exclusive(&file, &trace_path)?;
    Ok(Some(file))
}

/// The epochs left; `writer` on rank 0 only, which also writes the metrics and (with the
/// other ranks' workers) the checkpoints.
fn run_epochs(
    mut trainer: Trainer,
    mut writer: Option<TraceWriter<std::io::BufWriter<std::fs::File>>>,
    mut metrics: Vec<pb::EpochMetrics>,
    out: &Path,
    progress: &mut dyn Progress,
) -> Result<(), SessionError> {
    let config = trainer.config.clone();
    let ckpt = out.join(CHECKPOINT_FILE);
    let csv_path = out.join(METRICS_FILE);
    let timing_path = out.join(TIMING_FILE);
    progress.begin(trainer.epochs_done, config.epochs, config.cycles_per_epoch);
    let updates_before = trainer.sac().updates();
    for epoch in trainer.epochs_done..config.epochs {
        let report = match writer.as_mut() {
            Some(w) => trainer.epoch(epoch, w, |_| progress.cycle())?,
            None => trainer.epoch(epoch, &mut NotWritten, |_| progress.cycle())?,
        };
        if writer.is_some() {
            metrics.push(crate::learn::train::run::metrics_record(
                &report,
                config.eval_goals_per_class,
            ));
            write_atomic(&csv_path, &metrics_csv(&metrics))?;
            append_timing(&timing_path, &timing_row(&report))?;
        }
        let every = config.checkpoint_every_epochs;
        if (every > 0 && (epoch + 1) % every == 0) || epoch + 1 == config.epochs {
            checkpoint::save(&mut trainer, &ckpt)?;
        }
        progress.epoch(&report);
    }
    if let Some(w) = writer {
        w.finish()?;
    }
    // This session's updates: the traffic counters start with the process.
    progress.end(
        &trainer.collective.traffic(),
        trainer.sac().updates() - updates_before,
    );
    Ok(())
}

/// The metrics records as CSV: one row per epoch, one column per class rate and metric, in
/// the order they first appear.
pub fn metrics_csv(metrics: &[pb::EpochMetrics]) -> String {
    let mut classes: Vec<String> = Vec::new();
    let mut names: Vec<String> = Vec::new();
    for m in metrics {
        for c in &m.class_rates {
            if !classes.contains(&c.class_name) {
                classes.push(c.class_name.clone());
            }
        }
        for x in &m.metrics {
            if !names.contains(&x.name) {
                names.push(x.name.clone());
            }
        }
    }
    let mut s = String::from("epoch,global_success_rate");
    for c in &classes {
        let _ = write!(s, ",{c}");
    }
    for n in &names {
        let _ = write!(s, ",{n}");
    }
    s.push('\n');
    for m in metrics {
        let _ = write!(s, "{}", m.epoch);
        match m.global_success_rate {
            Some(g) => {
                let _ = write!(s, ",{g}");
            }
            None => s.push(','),
        }
        for c in &classes {
            match m.class_rates.iter().find(|r| &r.class_name == c) {
                Some(r) => {
                    let _ = write!(s, ",{}", r.success_rate.unwrap_or(f32::NAN));
                }
                None => s.push(','),
            }
        }
        for n in &names {
            match m
                .metrics
                .iter()
                .find(|x| &x.name == n)
                .and_then(|x| x.value)
            {
                Some(v) => {
                    let _ = write!(s, ",{v}");
                }
                None => s.push(','),
            }
        }
        s.push('\n');
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::learn::train::collective::ThreadRanks;

    fn tiny(epochs: u32) -> TrainConfig {
        TrainConfig {
            epochs,
            ..crate::learn::train::run::tests::tiny("rn")
        }
    }

    /// Runs `f` on `ranks` thread ranks, each with its collective.
    fn on_ranks(ranks: usize, f: impl Fn(Box<dyn Collective>) -> Result<(), SessionError> + Sync) {
        std::thread::scope(|s| {
            let f = &f;
            let handles: Vec<_> = ThreadRanks::connected(ranks)
                .into_iter()
                .map(|t| s.spawn(move || f(Box::new(t))))
                .collect();
            for h in handles {
                h.join().expect("a rank panicked").expect("a rank failed");
            }
        });
    }

    /// Resuming as several processes: rank 0 reads the checkpoint and sends each rank its
    /// share; the resumed run ends with the checkpoint and trace of a run never stopped, and
    /// one process is refused the checkpoint of two.
    #[test]
    fn a_run_of_two_processes_resumes_bit_for_bit_with_two_only() {
        let dir = std::env::temp_dir().join(format!("autotelic-session-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let (whole, split) = (dir.join("whole"), dir.join("split"));
        on_ranks(2, |c| {
            start_with(tiny(2), 3, &whole, "test", &mut Silent, c)
        });
        on_ranks(2, |c| {
            start_with(tiny(1), 3, &split, "test", &mut Silent, c)
        });
        let refused = resume(&split, Some(2), &mut Silent)
            .unwrap_err()
            .to_string();
        assert!(
            refused.contains("written by a run of 2 processes, and this run has 1"),
            "{refused}"
        );
        on_ranks(2, |c| resume_with(&split, Some(2), &mut Silent, c));
        let read = |d: &Path, f: &str| std::fs::read(d.join(f)).unwrap();
        assert!(
            read(&whole, CHECKPOINT_FILE) == read(&split, CHECKPOINT_FILE),
            "final checkpoints differ"
        );
        assert_eq!(read(&whole, METRICS_FILE), read(&split, METRICS_FILE));
        let (a, b) = (
            crate::trace::read_trace_file(whole.join(TRACE_FILE)).unwrap(),
            crate::trace::read_trace_file(split.join(TRACE_FILE)).unwrap(),
        );
        assert!(a.episodes == b.episodes && a.metrics == b.metrics);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
