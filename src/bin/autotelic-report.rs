//! `autotelic-report`: verifies a trace by re-simulating every episode bit for bit.
//! `main` alone maps outcomes to exit codes: 0 all verified, 1 error, 2 usage, 3 divergence or
//! data loss.

use std::path::PathBuf;
use std::process::ExitCode;

use autotelic::analysis::compare::{
    agent_name, compare, render_comparison, render_transfer, transfer_rows, RunOutcomes,
};
use autotelic::analysis::eval::cases::CaseSelection;
use autotelic::analysis::eval::evaluate_episode;
use autotelic::analysis::replay::world_config;
use autotelic::output::report::RerunCases;
use autotelic::output::report::{render_text, summarise, write_report};
use autotelic::say;
use autotelic::trace::{TraceError, TraceReader};
use autotelic::output::viz::rrd::{self, RerunSink, RrdError};
use autotelic::output::viz::scene;
use autotelic::output::{document, plots, tables};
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
    Writes to OUT (default reports/<trace stem>): index.html (self-contained) and report.md, summary.json,\n\
    episodes.csv, the per-epoch table epochs.csv and epochs.parquet, and plots/ (success per epoch and\n\
    class, the curriculum, failure counts; SVG and PNG), and failures.rrd: up to --rerun-cases failed\n\
    episodes per kind for the rerun viewer (`rerun OUT/failures.rrd`), one tab each with the 3-D world,\n\
    the goal's target configuration, the goal predicates and reward over the steps and the classification\n\
    in a text log; --rerun connect or --rerun spawn streams them to a live viewer instead. Given several traces, also compares the runs\n\
    (reports/comparison/ by default): comparison.json, the classes, global and transfer tables (CSV\n\
    and Parquet) and plots/ with mean +- std bands over seeds and a star where an agent differs from\n\
    --reference (p < 0.05).\n\n\
    `autotelic-report diagnose TRACE...` finds the seeds that part from the others (see its --help).\n\n\
    Exit codes:\n  0  every episode verified bit-exact, nothing lost\n  1  error: the file is missing, unreadable, not an autotelic trace, or of an unknown format version\n  2  usage error\n  3  divergence or data loss: a replay parted from the recording, the file was cut short\n     (the episodes before the cut are still verified and reported), a CRC failed, or a chunk\n     does not decompress (damaged bytes)"
)]
struct Cli {
    /// The traces to verify. With several, each is verified in turn and the runs are then
    /// compared: per agent (architecture, goal kind, scenario), epoch and class, mean +- std of
    /// the replayed success over seeds, and Welch's t-test of each agent against --reference.
    #[arg(required = true)]
    traces: Vec<PathBuf>,
    /// Directory for summary.json and episodes.csv (one trace only; with several, each trace's
    /// report goes to reports/<trace stem> and the comparison to this directory).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Reference agent of the comparison's t-tests.
    #[arg(long, default_value = "gn")]
    reference: String,
    /// Episodes replayed in parallel (default: all cores). The result does not depend on it.
    #[arg(long)]
    jobs: Option<usize>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    /// Where the failure cases go in rerun: `file [PATH]` (the default, OUT/failures.rrd),
    /// `connect [ADDR]` (a running viewer; ADDR is host:port or a rerun+http:// URL, default
    /// 127.0.0.1:9876), `spawn` (starts `rerun` from the PATH), or `off`. Give it after the
    /// traces, or as --rerun=MODE.
    #[arg(long, num_args = 1..=2, value_names = ["MODE", "ADDR"])]
    rerun: Vec<String>,
    /// Failure cases sent to rerun per failure kind: evaluation episodes first, then the
    /// latest epochs, then the smallest episode ids.
    #[arg(long, default_value_t = 4)]
    rerun_cases: usize,
}

/// `--rerun spawn run.mcap` would swallow the trace as an address: a second word that names a
/// trace (ends in .mcap) goes back to the traces.
fn split_rerun_words(words: &mut Vec<String>, traces: &mut Vec<PathBuf>) {
    if words.len() == 2 && words[1].ends_with(".mcap") {
        let trace = words.pop().expect("two words");
        traces.insert(0, PathBuf::from(trace));
    }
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

/// `autotelic-report diagnose TRACE...`.
#[derive(Parser)]
#[command(
    name = "autotelic-report diagnose",
    about = "Find the seeds whose success curves fall outside the others', and where they part.",
    long_about = "Find the seeds whose success curves fall outside the others', and where they part.\n\n\
    Verifies every trace (as autotelic-report does, writing each trace's report), groups the runs by\n\
    agent, and for every agent with at least 3 seeds finds each seed that parts from the others: the\n\
    first evaluation epoch from which its last-step success in some class stays outside the other\n\
    seeds' (|x - mean| >= max(0.25, 2 std), two evaluations running), the classes, its first failed\n\
    episodes there with their failure kinds, the other seeds' failure kinds, and a succeeding episode\n\
    of another seed to set beside it (one with the same goal when there is one). Writes OUT/diagnosis.json,\n\
    OUT/diagnosis.txt and OUT/diagnosis.rrd (default OUT: reports/diagnosis): for rerun, one tab per\n\
    departing seed with its first failed episode and the other seed's success side by side (3-D world,\n\
    goal predicates and reward, text log; see --rerun). Exit codes as autotelic-report."
)]
struct DiagnoseCli {
    #[arg(required = true)]
    traces: Vec<PathBuf>,
    /// Directory for diagnosis.json and diagnosis.txt.
    #[arg(long, default_value = "reports/diagnosis")]
    out: PathBuf,
    /// Episodes replayed in parallel (default: all cores).
    #[arg(long)]
    jobs: Option<usize>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    /// Where the side-by-sides go in rerun (each departing seed's first failed episode beside
    /// another seed's success of the same goal, or of the same class): `file [PATH]` (the
    /// default, OUT/diagnosis.rrd), `connect [ADDR]`, `spawn`, or `off`, as for
    /// autotelic-report.
    #[arg(long, num_args = 1..=2, value_names = ["MODE", "ADDR"])]
    rerun: Vec<String>,
}

fn diagnose_main() -> ExitCode {
    let args = std::env::args_os().skip(1).collect::<Vec<_>>();
    let mut dcli = match DiagnoseCli::try_parse_from(
        std::iter::once(std::ffi::OsString::from("autotelic-report diagnose"))
            .chain(args.into_iter().skip(1)),
    ) {
        Ok(c) => c,
        Err(e) => {
            let code = if e.use_stderr() { 2 } else { 0 };
            let _ = e.print();
            return ExitCode::from(code);
        }
    };
    split_rerun_words(&mut dcli.rerun, &mut dcli.traces);
    let sink = match RerunSink::parse(&dcli.rerun, &dcli.out.join("diagnosis.rrd")) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("autotelic-report diagnose: {e}");
            return ExitCode::from(2);
        }
    };
    let cli = Cli {
        traces: dcli.traces.clone(),
        out: None,
        reference: "gn".into(),
        jobs: dcli.jobs,
        quiet: dcli.quiet,
        rerun: vec!["file".into()],
        rerun_cases: 4,
    };
    let pool = match thread_pool(cli.jobs) {
        Ok(p) => p,
        Err(code) => return code,
    };
    let mut worst = 0u8;
    let mut runs = Vec::new();
    for path in &cli.traces {
        match verify(path, None, &cli, &pool) {
            Ok((code, run)) => {
                worst = worst.max(code);
                runs.push(run);
            }
            Err(code) => worst = worst.max(code),
        }
    }
    let d = autotelic::analysis::diagnose::diagnose(&runs);
    let text = autotelic::analysis::diagnose::render(&d);
    say!("{}", text.trim_end());
    let json = serde_json::to_string_pretty(&d).expect("a diagnosis serialises") + "\n";
    worst = worst.max(write_files(
        &dcli.out,
        &[("diagnosis.txt", text), ("diagnosis.json", json)],
    ));
    if let Some(sink) = sink {
        if let Err(e) = stream_side_by_sides(&d, &sink) {
            eprintln!("autotelic-report diagnose: {e}");
            worst = worst.max(1);
        }
    }
    ExitCode::from(worst)
}

/// The episodes `ids` of the trace at `path`, read by streaming it once.
/// The world configuration of the trace at `path` and its episodes `ids`, read by streaming
/// it once.
#[allow(clippy::type_complexity)]
fn fetch_episodes(
    path: &std::path::Path,
    ids: &std::collections::BTreeSet<u64>,
) -> Result<
    (
        autotelic::sim::world::WorldConfig,
        std::collections::BTreeMap<u64, autotelic::trace::Episode>,
    ),
    String,
> {
    let fail = |e: &dyn std::fmt::Display| format!("{}: {e}", path.display());
    let reader = TraceReader::open(path).map_err(|e| fail(&e))?;
    let config = world_config(reader.header()).map_err(|e| fail(&e))?;
    let mut found = std::collections::BTreeMap::new();
    for ep in reader.episodes() {
        let ep = ep.map_err(|e| fail(&e))?;
        if ids.contains(&ep.start.episode_id) {
            found.insert(ep.start.episode_id, ep);
            if found.len() == ids.len() {
                break;
            }
        }
    }
    Ok((config, found))
}

/// Streams, per departure with a contrast, its first failed episode beside the other seed's
/// success, one tab each.
fn stream_side_by_sides(
    d: &autotelic::analysis::diagnose::Diagnosis,
    sink: &RerunSink,
) -> Result<(), String> {
    use std::collections::{BTreeMap, BTreeSet};
    let pairs: Vec<(
        &autotelic::analysis::diagnose::Departure,
        &autotelic::analysis::diagnose::Case,
        &str,
        u64,
    )> = d
        .departures
        .iter()
        .filter_map(|p| {
            let case = p.cases.first()?;
            let (trace, id) = p.contrast.as_ref()?;
            Some((p, case, trace.as_str(), *id))
        })
        .collect();
    if pairs.is_empty() {
        if let RerunSink::File(p) = sink {
            let _ = std::fs::remove_file(p);
        }
        say!("no side-by-side for rerun: no departing seed has both a failure and a contrast");
        return Ok(());
    }
    let mut wanted: BTreeMap<&str, BTreeSet<u64>> = BTreeMap::new();
    for (p, case, trace, ok_id) in &pairs {
        wanted
            .entry(p.trace.as_str())
            .or_default()
            .insert(case.episode_id);
        wanted.entry(trace).or_default().insert(*ok_id);
    }
    let mut configs = BTreeMap::new();
    let mut episodes: BTreeMap<(&str, u64), autotelic::trace::Episode> = BTreeMap::new();
    for (trace, ids) in &wanted {
        let (config, found) = fetch_episodes(std::path::Path::new(trace), ids)?;
        configs.insert(*trace, config);
        for (id, ep) in found {
            episodes.insert((trace, id), ep);
        }
    }
    let mut scenes = Vec::new();
    let mut names = Vec::new();
    for (k, (p, case, trace, ok_id)) in pairs.iter().enumerate() {
        let failing = autotelic::analysis::eval::FailureKind::from_name(&case.kind);
        let mut side = Vec::new();
        for (which, tr, id, kind) in [
            ("failing", p.trace.as_str(), case.episode_id, failing),
            ("succeeding", *trace, *ok_id, None),
        ] {
            let ep = episodes
                .get(&(tr, id))
                .ok_or_else(|| format!("{tr}: episode {id} not found"))?;
            let (_, trajectory) = autotelic::analysis::replay::replay_episode_with(&configs[tr], ep, true);
            let trajectory =
                trajectory.ok_or_else(|| format!("{tr}: episode {id} does not replay"))?;
            let root = format!("diagnose/{k:02}/{which}");
            let s =
                scene::build(&root, tr, ep, &trajectory, kind).map_err(|e| format!("{tr}: {e}"))?;
            side.push(s);
        }
        let ok = side.pop().expect("two sides");
        let bad = side.pop().expect("two sides");
        names.push(format!(
            "{} seed {} epoch {} ({})",
            p.agent, p.seed, p.epoch, case.class
        ));
        scenes.push((bad, ok));
    }
    let refs: Vec<(&scene::Scene, &scene::Scene)> = scenes.iter().map(|(a, b)| (a, b)).collect();
    let blueprint = rrd::side_by_side_blueprint(&refs, &names);
    let mut recorder =
        rrd::Recorder::open(sink, "diagnosis", blueprint).map_err(|e| e.to_string())?;
    for (a, b) in &scenes {
        recorder.log_scene(a).map_err(|e| e.to_string())?;
        recorder.log_scene(b).map_err(|e| e.to_string())?;
    }
    let said = recorder.finish().map_err(|e| e.to_string())?;
    say!("{said}");
    Ok(())
}

/// The replay threads: `jobs`, or all cores.
fn thread_pool(jobs: Option<usize>) -> Result<rayon::ThreadPool, ExitCode> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(jobs.unwrap_or(0))
        .build()
        .map_err(|e| {
            eprintln!("autotelic-report: {e}");
            ExitCode::from(1)
        })
}

/// Writes each (file name, contents) into `dir` (created if needed) and says the last one;
/// on failure prints the error and returns exit code 1, else 0.
fn write_files(dir: &std::path::Path, files: &[(&str, String)]) -> u8 {
    let written = std::fs::create_dir_all(dir).and_then(|_| {
        files
            .iter()
            .try_for_each(|(name, text)| std::fs::write(dir.join(name), text))
    });
    match written {
        Ok(()) => {
            if let Some((name, _)) = files.last() {
                say!("wrote {}", dir.join(name).display());
            }
            0
        }
        Err(e) => {
            eprintln!("autotelic-report: {}: {e}", dir.display());
            1
        }
    }
}

fn main() -> ExitCode {
    if std::env::args_os().nth(1).is_some_and(|a| a == "diagnose") {
        return diagnose_main();
    }
    let mut cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let code = if e.use_stderr() { 2 } else { 0 };
            let _ = e.print();
            return ExitCode::from(code);
        }
    };
    split_rerun_words(&mut cli.rerun, &mut cli.traces);
    // Checked before any replay, so a typo costs nothing.
    if let Err(e) = RerunSink::parse(&cli.rerun, std::path::Path::new("failures.rrd")) {
        eprintln!("autotelic-report: {e}");
        return ExitCode::from(2);
    }
    let pool = match thread_pool(cli.jobs) {
        Ok(p) => p,
        Err(code) => return code,
    };
    let single = cli.traces.len() == 1;
    let mut worst = 0u8;
    let mut runs = Vec::new();
    for path in &cli.traces {
        let out = if single { cli.out.clone() } else { None };
        match verify(path, out, &cli, &pool) {
            Ok((code, run)) => {
                worst = worst.max(code);
                runs.push(run);
            }
            Err(code) => worst = worst.max(code),
        }
    }
    if !single && !runs.is_empty() {
        let comparison = compare(&runs, &cli.reference);
        say!("{}", render_comparison(&comparison).trim_end());
        let dir = cli
            .out
            .clone()
            .unwrap_or_else(|| PathBuf::from("reports").join("comparison"));
        let transfer = transfer_rows(&runs);
        let mut charts = plots::success_charts(&comparison);
        charts.extend(plots::transfer_chart(&transfer));
        if let Err(e) = plots::write_charts(&dir.join("plots"), &charts) {
            eprintln!("autotelic-report: {e}");
            worst = worst.max(1);
        }
        let json = serde_json::to_string_pretty(&comparison).expect("a comparison serialises");
        let mut files = vec![("comparison.json", json + "\n")];
        if !transfer.is_empty() {
            let text = render_transfer(&transfer);
            say!("{}", text.trim_end());
            files.push(("transfer.md", text));
        }
        worst = worst.max(write_files(&dir, &files));
        let written = tables::comparison_frames(&comparison).and_then(|(mut c, mut g)| {
            tables::write_frame(&mut c, &dir, "classes")?;
            tables::write_frame(&mut g, &dir, "global")?;
            tables::write_frame(&mut tables::final_frame(&comparison)?, &dir, "final")?;
            if !transfer.is_empty() {
                tables::write_frame(&mut tables::transfer_frame(&transfer)?, &dir, "transfer")?;
            }
            Ok(())
        });
        if let Err(e) = written {
            eprintln!("autotelic-report: {e}");
            worst = worst.max(1);
        }
    }
    ExitCode::from(worst)
}

/// Verifies one trace and writes its report; the exit code it deserves and its outcomes, or
/// the exit code of an error already printed.
fn verify(
    path: &std::path::Path,
    out: Option<PathBuf>,
    cli: &Cli,
    pool: &rayon::ThreadPool,
) -> Result<(u8, RunOutcomes), u8> {
    let fail = |msg: &dyn std::fmt::Display, code: u8| {
        eprintln!("autotelic-report: {}: {msg}", path.display());
        code
    };
    match std::fs::metadata(path) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Err(fail(&"no such file", 1)),
        Err(e) => return Err(fail(&e, 1)),
        Ok(m) if m.is_dir() => return Err(fail(&"is a directory, not a trace file", 1)),
        Ok(_) => {}
    }
    let reader = match TraceReader::open(path) {
        Ok(r) => r,
        Err(e) if is_damage(&e) => return Err(fail(&e, 3)),
        Err(e) => return Err(fail(&e, 1)),
    };
    let header = reader.header().clone();
    let config = world_config(&header).map_err(|e| fail(&e, 1))?;
    let bar = if cli.quiet {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new_spinner()
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "replaying {spinner} {pos} episodes {elapsed} ({per_sec})",
        )
        .expect("template"),
    );
    // The trace streams through in batches: memory holds one batch of decoded episodes (a few
    // per thread) and one small outcome per episode, whatever the file's size. Each episode is
    // replayed once and a failure classified right away (its trajectory then dropped).
    let batch_len = 4 * pool.current_num_threads().max(1);
    let mut stream = reader.episodes();
    let mut outcomes: Vec<(u64, _)> = Vec::new();
    let mut cases = CaseSelection::new(cli.rerun_cases);
    let read_batch = |stream: &mut autotelic::trace::EpisodeStream<_>| {
        let mut batch = Vec::with_capacity(batch_len);
        for item in stream.by_ref().take(batch_len) {
            match item {
                Ok(ep) => batch.push(ep),
                Err(e) if is_damage(&e) => return Err(fail(&e, 3)),
                Err(e) => return Err(fail(&e, 1)),
            }
        }
        Ok(batch)
    };
    // The next batch is decoded on this thread while the pool replays the current one, so
    // decompression and decoding overlap with replay; memory holds two batches.
    let mut batch = read_batch(&mut stream)?;
    while !batch.is_empty() {
        let mut done: Vec<(u64, _)> = Vec::new();
        let mut next = Ok(Vec::new());
        pool.in_place_scope(|scope| {
            scope.spawn(|_| {
                done = batch
                    .par_iter()
                    .map(|ep| {
                        let o = evaluate_episode(&config, ep);
                        bar.inc(1);
                        (ep.start.episode_id, o)
                    })
                    .collect();
            });
            next = read_batch(&mut stream);
        });
        for (ep, (_, outcome)) in batch.iter().zip(&done) {
            cases.offer(outcome, ep);
        }
        outcomes.extend(done);
        batch = next?;
    }
    bar.finish_and_clear();
    // Episodes in the order of their ids (the stream yields them as they end).
    outcomes.sort_by_key(|(id, _)| *id);
    let outcomes: Vec<_> = outcomes.into_iter().map(|(_, o)| o).collect();
    let integrity = stream.integrity().clone();
    let loss = stream.loss().cloned();
    let metrics = stream.metrics().to_vec();
    let file_bytes = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let summary = summarise(
        &name,
        file_bytes,
        &header,
        &integrity,
        loss.as_ref(),
        &outcomes,
    );
    say!("{}", render_text(&summary).trim_end());
    // A training run's trace is OUT/trace.mcap: name its report after the run directory.
    let mut stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "trace".into());
    if stem == "trace" {
        if let Some(dir) = path.parent().and_then(|d| d.file_name()) {
            stem = dir.to_string_lossy().into_owned();
        }
    }
    let out = out.unwrap_or_else(|| PathBuf::from("reports").join(stem.clone()));
    let mut summary = summary;
    let mut rerun_failed = false;
    match stream_failures(&config, &name, &stem, &out, cli, cases) {
        Ok(r) => summary.rerun = r,
        Err(e) => {
            eprintln!("autotelic-report: {}: {e}", path.display());
            rerun_failed = true;
        }
    }
    if let Err(e) = write_report(&out, &summary, &outcomes) {
        eprintln!("autotelic-report: {}: {e}", out.display());
        return Err(1);
    }
    say!("wrote {}", out.join("summary.json").display());
    let run = RunOutcomes {
        // The path as given: run directories often all hold a trace.mcap.
        trace: path.display().to_string(),
        agent: agent_name(&header),
        seed: header.run_seed,
        outcomes,
    };
    // Plots of this run: success per epoch and class, the curriculum, the failures.
    let mut charts = plots::success_charts(&compare(std::slice::from_ref(&run), ""));
    charts.extend(plots::curriculum_charts(&metrics));
    charts.extend(plots::failure_chart(&summary));
    let epochs = autotelic::output::report::epoch_table(&run.outcomes);
    if let Err(e) = tables::epochs_frame(&epochs)
        .and_then(|mut df| tables::write_frame(&mut df, &out, "epochs"))
    {
        eprintln!("autotelic-report: {e}");
        return Err(1);
    }
    let figures = match plots::write_charts(&out.join("plots"), &charts) {
        Ok(f) => f,
        Err(e) => {
            eprintln!("autotelic-report: {e}");
            return Err(1);
        }
    };
    for (file, text) in [
        (
            "index.html",
            document::html(&summary, &epochs, &header.config_json, &figures),
        ),
        (
            "report.md",
            document::markdown(&summary, &epochs, &header.config_json, &figures),
        ),
    ] {
        if let Err(e) = std::fs::write(out.join(file), text) {
            eprintln!("autotelic-report: {}: {e}", out.join(file).display());
            return Err(1);
        }
    }
    say!("wrote {}", out.join("index.html").display());
    let code = if !summary.all_verified {
        3
    } else if rerun_failed {
        1
    } else {
        0
    };
    Ok((code, run))
}

/// Streams the selected failure cases to rerun as `--rerun` says (default OUT/failures.rrd);
/// what went where, or `None` with nothing to show or `--rerun off`.
fn stream_failures(
    config: &autotelic::sim::world::WorldConfig,
    trace_name: &str,
    stem: &str,
    out: &std::path::Path,
    cli: &Cli,
    cases: CaseSelection,
) -> Result<Option<RerunCases>, RrdError> {
    let default_file = out.join("failures.rrd");
    let Some(sink) = RerunSink::parse(&cli.rerun, &default_file)? else {
        return Ok(None);
    };
    if cases.is_empty() {
        // A stale file from an earlier report of this directory would mislead.
        if let RerunSink::File(p) = &sink {
            let _ = std::fs::remove_file(p);
        }
        say!("no failure cases for rerun");
        return Ok(None);
    }
    let mut scenes = Vec::new();
    let mut names = Vec::new();
    for (k, (kind, ep)) in cases.into_cases().into_iter().enumerate() {
        let (_, trajectory) = autotelic::analysis::replay::replay_episode_with(config, &ep, true);
        let Some(trajectory) = trajectory else {
            continue;
        };
        let root = format!(
            "failures/{k:02}_{}_ep{}",
            scene::path_part(kind.name()),
            ep.start.episode_id
        );
        match scene::build(&root, trace_name, &ep, &trajectory, Some(kind)) {
            Ok(s) => {
                names.push(format!(
                    "{} ep {} ({})",
                    kind.name(),
                    ep.start.episode_id,
                    ep.start.goal_class
                ));
                scenes.push(s);
            }
            Err(e) => eprintln!("autotelic-report: {trace_name}: {e}"),
        }
    }
    let refs: Vec<&scene::Scene> = scenes.iter().collect();
    let blueprint = rrd::tabs_blueprint(&refs, &names);
    let mut recorder = rrd::Recorder::open(&sink, &format!("failures-{stem}"), blueprint)?;
    for s in &scenes {
        recorder.log_scene(s)?;
    }
    let said = recorder.finish()?;
    say!("{said}");
    let destination = match &sink {
        RerunSink::File(p) if p == &default_file => "failures.rrd".to_string(),
        RerunSink::File(p) => p.display().to_string(),
        RerunSink::Connect(url) => url.clone(),
        RerunSink::Spawn => "a spawned viewer".to_string(),
    };
    Ok(Some(RerunCases {
        destination,
        per_kind: cli.rerun_cases,
        episodes: scenes.iter().map(|s| s.episode_id).collect(),
    }))
}
