//! `autotelic-report`: verifies a trace by re-simulating every episode bit for bit.
//! `main` alone maps outcomes to exit codes: 0 all verified, 1 error, 2 usage, 3 divergence or
//! data loss.

use std::path::PathBuf;
use std::process::ExitCode;

use autotelic::eval::evaluate_episode;
use autotelic::replay::world_config;
use autotelic::report::{render_text, summarise, write_report};
use autotelic::say;
use autotelic::trace::{read_trace_file, TraceError};
use clap::Parser;
use rayon::prelude::*;

#[derive(Parser)]
#[command(
    name = "autotelic-report",
    version,
    about = "Verify an autotelic trace by re-simulating every episode bit for bit.",
    long_about = "Verify an autotelic trace by re-simulating every episode bit for bit.\n\n\
    Reads TRACE (an MCAP file written by `autotelic`), checks every chunk, data-section and summary CRC,\n\
    rebuilds each episode's world from its start record, replays the recorded actions, and compares at\n\
    every step the world-state hash, the observation bits, the recomputed achieved goal and the reward.\n\
    Success per class is recomputed from the replayed states and set against the recorded one, and\n\
    every verified failed episode is given a kind (top-first-carry, knocked-off-table, never-grasped,\n\
    reached-then-undone, one-predicate-short, other) by rules on the replayed states, which the\n\
    summary prints.\n\n\
    Writes <OUT>/summary.json and <OUT>/episodes.csv (default OUT: reports/<trace stem>).\n\n\
    Exit codes:\n  0  every episode verified bit-exact, nothing lost\n  1  error: the file is missing, unreadable, not an autotelic trace, or of an unknown format version\n  2  usage error\n  3  divergence or data loss: a replay parted from the recording, the file was cut short\n     (the episodes before the cut are still verified and reported), a CRC failed, or a chunk\n     does not decompress (damaged bytes)"
)]
struct Cli {
    /// The trace to verify.
    trace: PathBuf,
    /// Directory for summary.json and episodes.csv.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Episodes replayed in parallel (default: all cores). The result does not depend on it.
    #[arg(long)]
    jobs: Option<usize>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

fn fail(path: &std::path::Path, msg: impl std::fmt::Display, code: u8) -> ExitCode {
    eprintln!("autotelic-report: {}: {msg}", path.display());
    ExitCode::from(code)
}

/// Damaged bytes in the data: a CRC mismatch, or a chunk that does not decompress (a flipped
/// byte in zstd data often breaks the decompression before the chunk CRC can be checked). Both
/// are data loss (exit 3), not a file of the wrong kind (exit 1).
fn is_damage(e: &TraceError) -> bool {
    matches!(
        e,
        TraceError::BadCrc { .. } | TraceError::BadChunk { .. } | TraceError::Corrupt { .. }
    )
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let code = if e.use_stderr() { 2 } else { 0 };
            let _ = e.print();
            return ExitCode::from(code);
        }
    };
    let path = &cli.trace;
    match std::fs::metadata(path) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return fail(path, "no such file", 1),
        Err(e) => return fail(path, e, 1),
        Ok(m) if m.is_dir() => return fail(path, "is a directory, not a trace file", 1),
        Ok(_) => {}
    }
    let trace = match read_trace_file(path) {
        Ok(t) => t,
        Err(e) if is_damage(&e) => return fail(path, e, 3),
        Err(e) => return fail(path, e, 1),
    };
    let config = match world_config(&trace.header) {
        Ok(c) => c,
        Err(e) => return fail(path, e, 1),
    };
    let pool = match rayon::ThreadPoolBuilder::new()
        .num_threads(cli.jobs.unwrap_or(0))
        .build()
    {
        Ok(p) => p,
        Err(e) => return fail(path, e, 1),
    };
    let bar = if cli.quiet {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new(trace.episodes.len() as u64)
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "replaying {bar:40} {pos}/{len} episodes {elapsed}",
        )
        .expect("template"),
    );
    // Keeping every episode's trajectory costs about 1% of the replay, so each episode is
    // replayed once and a failure classified right away (its trajectory then dropped).
    let outcomes: Vec<_> = pool.install(|| {
        trace
            .episodes
            .par_iter()
            .map(|ep| {
                let o = evaluate_episode(&config, ep);
                bar.inc(1);
                o
            })
            .collect()
    });
    bar.finish_and_clear();
    let file_bytes = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let summary = summarise(
        &name,
        file_bytes,
        &trace.header,
        &trace.integrity,
        trace.loss.as_ref(),
        &outcomes,
    );
    say!("{}", render_text(&summary).trim_end());
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "trace".into());
    let out = cli
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("reports").join(stem));
    if let Err(e) = write_report(&out, &summary, &outcomes) {
        return fail(&out, e, 1);
    }
    say!("wrote {}", out.join("summary.json").display());
    if summary.all_verified {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(3)
    }
}
