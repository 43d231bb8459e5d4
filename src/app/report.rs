//! `autotelic-report TRACE...`: verify each trace by re-simulating every episode bit for bit,
//! write its report (summary, tables, plots, HTML and Markdown, failure cases for rerun), and
//! with several traces compare the runs.

use std::path::{Path, PathBuf};

use super::{write_files, Completion, Error, Progress};
use crate::analysis::baseline::{self, random_policy_success};
use crate::analysis::compare::{
    agent_name, compare, compare_with_window, render_comparison, render_transfer, transfer_rows,
    RunOutcomes, RunRates,
};
use crate::analysis::eval::cases::CaseSelection;
use crate::analysis::eval::EpisodeOutcome;
use crate::analysis::health::{self, EpisodesCounted, EpochHandling, HealthContext};
use crate::analysis::replay::{replay_episode_with, world_config, VerifiedEnds};
use crate::analysis::stream::{episodes_held, replay_stream};
use crate::learn::train::session::{TIMING_FILE, TRACE_FILE};
use crate::output::report::{
    epoch_table, render_text, summarise, write_report, BaselineLine, HealthLine, RerunCases,
};
use crate::output::run_file::{self, RunFile};
use crate::output::viz::rrd::{self, RerunSink, RerunTarget};
use crate::output::viz::scene;
use crate::output::{document, plots, tables};
use crate::sim::goals::GoalKind;
use crate::sim::world::WorldConfig;
use crate::trace::rollout::EPISODE_STEPS;
use crate::trace::TraceReader;

/// How traces are verified and reported.
#[derive(Clone, Debug)]
pub struct ReportOptions {
    /// The report directory of a single trace (default `reports/<run name>`); with several
    /// traces, the comparison's directory (default `reports/comparison`).
    pub out: Option<PathBuf>,
    /// The reference agent of the comparison's t-tests.
    pub reference: String,
    /// How many of each seed's last evaluations the comparison's window rows average.
    pub window_evals: usize,
    /// The window's last epoch (equal epochs); `None`: each seed's own last evaluations.
    pub window_end_epoch: Option<u32>,
    /// Replay threads (default: all cores). The result does not depend on it.
    pub jobs: Option<usize>,
    /// Where the failure cases go (default `<report>/failures.rrd`).
    pub rerun: RerunTarget,
    /// Failure cases per failure kind.
    pub rerun_cases: usize,
}

impl Default for ReportOptions {
    fn default() -> ReportOptions {
        ReportOptions {
            out: None,
            reference: "gn".into(),
            window_evals: crate::analysis::compare::DEFAULT_WINDOW_EVALS,
            window_end_epoch: None,
            jobs: None,
            rerun: RerunTarget::default(),
            rerun_cases: 4,
        }
    }
}

/// One verified trace.
#[derive(Debug)]
pub struct VerifiedTrace {
    /// Its episodes' outcomes, for comparisons.
    pub run: RunOutcomes,
    /// Loss (a divergence, a cut, a CRC) and the errors that did not stop the report (rerun).
    pub completion: Completion,
}

/// Verifies every trace in turn (an error in one does not stop the others) and, with several,
/// compares the runs.
pub fn report(
    traces: &[PathBuf],
    opts: &ReportOptions,
    progress: &dyn Progress,
) -> Result<Completion, Error> {
    let single = traces.len() == 1;
    let out = opts.out.as_deref().filter(|_| single);
    let dir = opts
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("reports").join("comparison"));
    if !single {
        // Before the replays, which can take long.
        super::check_output_dir(&dir)?;
    }
    let (outcomes, mut completion) = verify_traces(traces, out, opts, progress)?;
    if !single && !outcomes.is_empty() {
        let runs: Vec<RunRates> = outcomes.iter().map(RunRates::of).collect();
        if let Some(e) = duplicate_seed(runs.iter().map(|r| (Path::new(&r.trace), r))) {
            // Each trace's report stands; the comparison would let one seed replace the other.
            completion.fail(e, progress);
            return Ok(completion);
        }
        let signals: Vec<(String, &[crate::trace::EpochMetrics])> = outcomes
            .iter()
            .map(|r| (r.agent.clone(), &r.metrics[..]))
            .collect();
        for e in write_comparison(
            &runs,
            &signals,
            &opts.reference,
            (opts.window_evals, opts.window_end_epoch),
            &dir,
            progress,
        ) {
            completion.fail(e, progress);
        }
    }
    Ok(completion)
}

/// Verifies each trace in turn (an error in one does not stop the others), its report in
/// `out` if given, else in `reports/<run name>`: the runs that verified, and what happened.
pub fn verify_traces(
    traces: &[PathBuf],
    out: Option<&Path>,
    opts: &ReportOptions,
    progress: &dyn Progress,
) -> Result<(Vec<RunOutcomes>, Completion), Error> {
    let pool = super::thread_pool(opts.jobs)?;
    let mut completion = Completion::clean();
    let mut runs = Vec::new();
    for path in traces {
        match verify_trace(path, out.map(Path::to_path_buf), opts, &pool, progress) {
            Ok(v) => {
                completion.absorb(v.completion);
                runs.push(v.run);
            }
            Err(e) => completion.fail(e, progress),
        }
    }
    Ok((runs, completion))
}

/// Compares `runs` and writes the comparison into `dir`: comparison.json, transfer.md, the
/// classes, global, final and transfer tables, and plots. Returns the errors (each part is
/// written even when another failed).
pub fn write_comparison(
    runs: &[RunRates],
    signals: &[(String, &[crate::trace::EpochMetrics])],
    reference: &str,
    (window_evals, window_end_epoch): (usize, Option<u32>),
    dir: &Path,
    progress: &dyn Progress,
) -> Vec<Error> {
    let mut errors = Vec::new();
    let comparison = compare_with_window(runs, reference, window_evals, window_end_epoch);
    progress.say(render_comparison(&comparison).trim_end());
    let transfer = transfer_rows(runs);
    let mut charts = plots::success_charts(&comparison);
    charts.extend(plots::transfer_chart(&transfer));
    // The runs' training signals, when the traces were read (not from run files).
    charts.extend(plots::signals_chart(signals, Vec::new()));
    if let Err(e) = plots::write_charts(&dir.join("plots"), &charts) {
        errors.push(e.into());
    }
    let json = serde_json::to_string_pretty(&comparison).expect("a comparison serialises");
    let mut files = vec![("comparison.json", json + "\n")];
    if !transfer.is_empty() {
        let text = render_transfer(&transfer);
        progress.say(text.trim_end());
        files.push(("transfer.md", text));
    }
    if let Err(e) = write_files(dir, &files, progress) {
        errors.push(e);
    }
    let written = tables::comparison_frames(&comparison).and_then(|(mut c, mut g)| {
        tables::write_frame(&mut c, dir, "classes")?;
        tables::write_frame(&mut g, dir, "global")?;
        tables::write_frame(&mut tables::final_frame(&comparison)?, dir, "final")?;
        tables::write_frame(&mut tables::window_frame(&comparison)?, dir, "window")?;
        if !transfer.is_empty() {
            tables::write_frame(&mut tables::transfer_frame(&transfer)?, dir, "transfer")?;
        }
        Ok(())
    });
    if let Err(e) = written {
        errors.push(e.into());
    }
    errors
}

/// How `autotelic-report compare` compares runs already verified.
#[derive(Clone, Debug)]
pub struct CompareOptions {
    /// The comparison's directory.
    pub out: PathBuf,
    /// The reference agent of the t-tests.
    pub reference: String,
    /// How many of each seed's last evaluations the window rows average.
    pub window_evals: usize,
    /// The window's last epoch (equal epochs); `None`: each seed's own last evaluations.
    pub window_end_epoch: Option<u32>,
}

/// Compares runs that earlier reports verified, from their run files (`run.json`, or a report
/// directory holding one), without re-simulating them. A run file that says not every
/// episode verified is compared on its verified episodes and counts as loss (exit 3), as its
/// trace would; two files of one agent and seed are refused (a seed would silently replace
/// the other).
pub fn compare_reports(
    inputs: &[PathBuf],
    opts: &CompareOptions,
    progress: &dyn Progress,
) -> Result<Completion, Error> {
    super::check_output_dir(&opts.out)?;
    let mut completion = Completion::clean();
    let mut files: Vec<(PathBuf, RunFile)> = Vec::new();
    for input in inputs {
        let path = if input.is_dir() {
            input.join("run.json")
        } else {
            input.clone()
        };
        if let Err(e) = check_input(&path) {
            completion.fail(e, progress);
            continue;
        }
        match run_file::read(&path) {
            Ok(file) => files.push((path, file)),
            Err(source) => completion.fail(Error::RunFile { path, source }, progress),
        }
    }
    if let Some(e) = duplicate_seed(files.iter().map(|(p, f)| (p.as_path(), &f.run))) {
        return Err(e);
    }
    if files.is_empty() {
        if completion.errors.is_empty() {
            return Err(Error::Usage("no run files to compare".into()));
        }
        return Ok(completion);
    }
    for (path, file) in &files {
        progress.say(&format!(
            "{}: {} seed {}, {} ({} bytes, blake3 {}), {} of {} episodes verified by {}",
            path.display(),
            file.run.agent,
            file.run.seed,
            file.trace_name,
            file.trace_bytes,
            file.trace_blake3.chars().take(16).collect::<String>(),
            file.verified_episodes,
            file.episodes,
            file.written_by
        ));
        if !file.all_verified {
            progress.warn(&format!("{}: {}", path.display(), loss_line(file)));
            completion.loss = true;
        }
    }
    let runs: Vec<RunRates> = files.into_iter().map(|(_, f)| f.run).collect();
    for e in write_comparison(
        &runs,
        &[],
        &opts.reference,
        (opts.window_evals, opts.window_end_epoch),
        &opts.out,
        progress,
    ) {
        completion.fail(e, progress);
    }
    Ok(completion)
}

/// What a run file says its trace lost: a cut file whose every episode verified (a run
/// stopped by a time budget) says just that.
/// Why a verified trace counts as loss (exit 3): its divergences, its data loss, what was
/// left unverified.
fn loss_reason(s: &crate::output::report::Summary) -> String {
    let mut what = Vec::new();
    if s.being_written {
        what.push("another process is still writing the file".to_string());
    }
    if let Some(first) = s.divergences.first() {
        what.push(format!(
            "{} of {} episodes diverged (first: {first})",
            s.divergences.len(),
            s.episodes
        ));
    }
    if let Some(loss) = &s.data_loss {
        what.push(format!("data loss: {loss}"));
    }
    if what.is_empty() {
        what.push(format!(
            "{} of {} episodes verified",
            s.verified_episodes, s.episodes
        ));
    }
    format!("not verified: {}", what.join("; "))
}

fn loss_line(file: &RunFile) -> String {
    let loss = file.data_loss.as_deref().unwrap_or("data was lost");
    if file.divergences == 0 && file.verified_episodes == file.episodes {
        return format!(
            "all {} episodes of {} verified, but {loss}",
            file.episodes, file.run.trace
        );
    }
    let mut what = Vec::new();
    if file.divergences > 0 {
        what.push(format!("{} episodes diverged", file.divergences));
    }
    what.extend(file.data_loss.clone());
    if file.verified_episodes < file.episodes {
        what.push(format!(
            "{} of {} episodes verified",
            file.verified_episodes, file.episodes
        ));
    }
    format!(
        "not every episode of {} verified ({}); its verified episodes are compared",
        file.run.trace,
        what.join("; ")
    )
}

/// A usage error naming the first two inputs of one agent and seed, if any: a comparison
/// keys seeds by number, so one would silently replace the other.
fn duplicate_seed<'a>(runs: impl Iterator<Item = (&'a Path, &'a RunRates)>) -> Option<Error> {
    let runs: Vec<(&Path, &RunRates)> = runs.collect();
    runs.iter().enumerate().find_map(|(k, (path, run))| {
        runs[..k]
            .iter()
            .find(|(_, r)| r.agent == run.agent && r.seed == run.seed)
            .map(|(earlier, _)| {
                Error::Usage(format!(
                    "{} and {} are both {} seed {}: give each seed of an agent once",
                    earlier.display(),
                    path.display(),
                    run.agent,
                    run.seed
                ))
            })
    })
}

/// The report directory's name for the trace at `path`: its stem, or for a training run's
/// `DIR/trace.mcap` the run directory's name.
pub fn run_name(path: &Path) -> String {
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "trace".into());
    if stem == "trace" {
        if let Some(dir) = path.parent().and_then(|d| d.file_name()) {
            return dir.to_string_lossy().into_owned();
        }
    }
    stem
}

/// Refuses a path that is missing or a directory, before anything is read.
pub fn check_input(path: &Path) -> Result<(), Error> {
    let input = |reason| Error::Input {
        path: path.to_path_buf(),
        reason,
    };
    match std::fs::metadata(path) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Err(input("no such file")),
        Err(source) => Err(Error::Read {
            path: path.to_path_buf(),
            source,
        }),
        Ok(m) if m.is_dir() => Err(input("is a directory, not a trace file")),
        Ok(_) => Ok(()),
    }
}

/// Verifies one trace and writes its report into `out` (default `reports/<run name>`).
pub fn verify_trace(
    path: &Path,
    out: Option<PathBuf>,
    opts: &ReportOptions,
    pool: &rayon::ThreadPool,
    progress: &dyn Progress,
) -> Result<VerifiedTrace, Error> {
    check_input(path)?;
    let stem = run_name(path);
    let out = out.unwrap_or_else(|| PathBuf::from("reports").join(&stem));
    // Refused before the replay, which can take minutes: an output directory that cannot be
    // written.
    super::check_output_dir(&out)?;
    // Asked before the reading starts: a writer that ends while the file is read leaves the
    // records it had written, so the report still covers only those.
    let being_written = crate::trace::is_being_written(path);
    let reader = TraceReader::open(path).map_err(|e| Error::trace(path, e))?;
    let header = reader.header().clone();
    let config = world_config(&header).map_err(|source| Error::Header {
        path: path.to_path_buf(),
        source,
    })?;
    // The trace streams through the pool (`analysis::stream`): memory holds a bounded number
    // of decoded episodes and one small outcome per episode.
    progress.begin("replaying", None);
    let mut stream = reader.episodes();
    let mut cases = CaseSelection::new(opts.rerun_cases);
    let replayed = replay_stream(
        &config,
        &mut stream,
        pool,
        episodes_held(pool.current_num_threads()),
        &|| progress.advance(1),
        &mut |ep, outcome| cases.offer(outcome, ep),
    );
    progress.end();
    let outcomes = replayed.map_err(|e| Error::trace(path, e))?;
    let integrity = stream.integrity().clone();
    let loss = stream.loss().cloned();
    let metrics = stream.metrics().to_vec();
    let file_bytes = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let mut summary = summarise(
        &name,
        file_bytes,
        &header,
        &integrity,
        loss.as_ref(),
        &outcomes,
    );
    if being_written {
        summary.being_written = true;
        summary.all_verified = false;
    }
    if !metrics.is_empty() {
        // A training run: its health, read against a random policy on its own world.
        let handling = training_handling(&metrics, &outcomes);
        let (lines, baseline) = health_of(&header, &config, &metrics, handling, progress)?;
        summary.health = lines;
        summary.random_baseline = baseline;
    }
    summary.title = format!(
        "{stem}: {}, seed {}",
        crate::analysis::compare::agent_name(&header),
        header.run_seed
    );
    progress.say(render_text(&summary).trim_end());
    let mut completion = Completion {
        loss: !summary.all_verified,
        errors: Vec::new(),
    };
    if completion.loss {
        // The exit code's reason on standard error, one line, `--quiet` or not: the summary
        // above goes to standard output, which a script may not show.
        progress.warn(&format!("{}: {}", path.display(), loss_reason(&summary)));
    }
    let default_file = out.join("failures.rrd");
    // What each replayed episode vouches for, for the cases that continue one.
    let mut ends = VerifiedEnds::default();
    outcomes.iter().for_each(|o| ends.record(&o.verdict));
    let failures = FailureCases { cases, ends };
    match stream_failures(
        &config,
        &name,
        &stem,
        &default_file,
        opts,
        failures,
        progress,
    ) {
        Ok(r) => summary.rerun = r,
        // Said now: a later step that fails would otherwise take it with it.
        Err(source) => completion.fail(
            Error::Rerun {
                path: path.to_path_buf(),
                source,
            },
            progress,
        ),
    }
    let run = RunOutcomes {
        // The path as given: run directories often all hold a trace.mcap.
        trace: path.display().to_string(),
        agent: agent_name(&header),
        seed: header.run_seed,
        // A training run's epochs end with a metrics record; a demo (scripted) has none.
        complete_epochs: (!crate::analysis::compare::is_demo(&header))
            .then(|| metrics.iter().map(|m| m.epoch).collect()),
        outcomes,
        metrics: metrics.clone(),
    };
    write_report(&out, &summary, &run.outcomes).map_err(|e| Error::write(&out, e))?;
    progress.say(&format!("wrote {}", out.join("summary.json").display()));
    // What a later `autotelic-report compare` reads; the trace named by its bytes.
    let trace_blake3 = run_file::file_blake3(path).map_err(|source| Error::Read {
        path: path.to_path_buf(),
        source,
    })?;
    let file = RunFile {
        format: run_file::FORMAT.into(),
        version: run_file::VERSION,
        written_by: format!("autotelic-report {}", env!("CARGO_PKG_VERSION")),
        trace_name: name.clone(),
        trace_bytes: file_bytes,
        trace_blake3,
        episodes: summary.episodes,
        verified_episodes: summary.verified_episodes,
        divergences: summary.divergences.len(),
        data_loss: summary.data_loss.clone(),
        all_verified: summary.all_verified,
        run: RunRates::of(&run),
    };
    run_file::write(&out, &file).map_err(|e| Error::write(&out.join("run.json"), e))?;
    // Plots of this run: success per epoch and class, the curriculum, the failures.
    let mut charts = plots::success_charts(&compare(std::slice::from_ref(&file.run), ""));
    // A run directory's timings: only beside a run's own trace.mcap (a copied or renamed
    // trace next to another run's timing.csv would plot that run's throughput).
    let timing = if name == TRACE_FILE {
        throughput_panels(&path.with_file_name(TIMING_FILE))
    } else {
        Vec::new()
    };
    charts.extend(plots::signals_chart(
        &[(run.agent.clone(), &metrics[..])],
        timing,
    ));
    charts.extend(plots::curriculum_charts(&metrics));
    charts.extend(plots::failure_chart(&summary));
    let epochs = epoch_table(&run.outcomes);
    tables::epochs_frame(&epochs)
        .and_then(|mut df| tables::write_frame(&mut df, &out, "epochs"))?;
    let figures = plots::write_charts(&out.join("plots"), &charts)?;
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
        let target = out.join(file);
        std::fs::write(&target, text).map_err(|e| Error::write(&target, e))?;
    }
    let signals_page = out.join("signals.html");
    match document::signals_html(&summary, &figures) {
        Some(text) => {
            std::fs::write(&signals_page, text).map_err(|e| Error::write(&signals_page, e))?
        }
        // A stale page from an earlier report of this directory would mislead.
        None => {
            let _ = std::fs::remove_file(&signals_page);
        }
    }
    progress.say(&format!("wrote {}", out.join("index.html").display()));
    Ok(VerifiedTrace { run, completion })
}

/// What the training episodes did with the blocks, per epoch in epoch order (the stacks-unseen
/// health rule reads it): every one, from the training's own counts where each epoch with
/// training episodes has them (`lifted_share`, `stacked_share`), else the recorded ones that
/// verified.
fn training_handling(
    metrics: &[crate::trace::EpochMetrics],
    outcomes: &[EpisodeOutcome],
) -> (Vec<EpochHandling>, EpisodesCounted) {
    let value = |m: &crate::trace::EpochMetrics, name: &str| {
        m.metrics
            .iter()
            .find(|x| x.name == name)
            .and_then(|x| x.value)
    };
    // Every epoch with training episodes must have the counts (a run resumed across builds may
    // have them for some epochs only: then none is used).
    let counted = metrics.iter().any(|m| value(m, "stacked_share").is_some());
    let every: Option<Vec<EpochHandling>> = metrics
        .iter()
        .filter_map(|m| {
            let episodes = value(m, "train_episodes").unwrap_or(0.0);
            if episodes <= 0.0 {
                return None;
            }
            // The shares are counts over `episodes`: rounding gives the counts back.
            let count = |name| value(m, name).map(|share| (share * episodes).round() as u64);
            Some(
                count("lifted_share")
                    .zip(count("stacked_share"))
                    .map(|(lifted, stacked)| EpochHandling {
                        epoch: m.epoch,
                        episodes: episodes as u64,
                        lifted_episodes: lifted,
                        stacked_episodes: stacked,
                    }),
            )
        })
        .collect();
    if let Some(mut every) = every.filter(|_| counted) {
        every.sort_by_key(|h| h.epoch);
        return (every, EpisodesCounted::Every);
    }
    (recorded_handling(outcomes), EpisodesCounted::Recorded)
}

/// What the recorded training episodes that verified did with the blocks, per epoch in epoch
/// order.
fn recorded_handling(outcomes: &[EpisodeOutcome]) -> Vec<EpochHandling> {
    let mut by_epoch: std::collections::BTreeMap<u32, EpochHandling> = Default::default();
    for o in outcomes {
        let (crate::trace::Phase::Train, Some(h)) = (o.verdict.phase, o.handling) else {
            continue;
        };
        let e = by_epoch.entry(o.verdict.epoch).or_insert(EpochHandling {
            epoch: o.verdict.epoch,
            ..EpochHandling::default()
        });
        e.episodes += 1;
        e.lifted_episodes += u64::from(h.lifted_steps > 0);
        e.stacked_episodes += u64::from(h.stacked_steps > 0);
    }
    by_epoch.into_values().collect()
}

/// Random-policy episodes per class for the baseline of the health checks.
pub const BASELINE_GOALS_PER_CLASS: usize = 20;

/// The health checks of a training trace, and the random-policy baseline they read: simulated
/// here on the trace's world, goal kind and episode length, from the stream `random-baseline`
/// of the run seed (so the same trace gives the same baseline).
fn health_of(
    header: &crate::trace::RunHeader,
    world: &WorldConfig,
    metrics: &[crate::trace::EpochMetrics],
    (training_handling, counted): (Vec<EpochHandling>, EpisodesCounted),
    progress: &dyn Progress,
) -> Result<(Vec<HealthLine>, Vec<BaselineLine>), Error> {
    let config: serde_json::Value = serde_json::from_str(&header.config_json).unwrap_or_default();
    let kind = match config.get("goal_kind").and_then(|g| g.as_str()) {
        Some("continuous") => GoalKind::Continuous,
        _ => GoalKind::Semantic,
    };
    let steps = config
        .get("episode_steps")
        .and_then(|v| v.as_u64())
        .map_or(EPISODE_STEPS, |v| v as u32);
    let gamma = config.get("gamma").and_then(|v| v.as_f64()).unwrap_or(0.98);
    // Absent from configurations recorded before the setting: those builds drew anywhere.
    let base = crate::sim::goals::BaseDraw::from_setting(
        config
            .get("base_clear_of_gripper")
            .and_then(|v| v.as_bool())
            .unwrap_or(false),
    );
    progress.say(&format!(
        "random-policy baseline: {BASELINE_GOALS_PER_CLASS} episodes per class"
    ));
    // Absent while 0 (and from configurations recorded before the setting).
    let air_target_p = config
        .get("air_target_p")
        .and_then(|v| v.as_f64())
        .unwrap_or(0.0);
    let seed = crate::sim::rng::Rng::derive_seed(header.run_seed, "random-baseline", 0);
    // A baseline that cannot be simulated leaves its one rule unchecked, not the report.
    let baseline = random_policy_success(
        world,
        kind,
        BASELINE_GOALS_PER_CLASS,
        seed,
        steps,
        base,
        air_target_p,
    );
    let classes = match baseline {
        Ok(c) => c,
        Err(e) => {
            progress.warn(&format!("random-policy baseline not simulated: {e}"));
            Vec::new()
        }
    };
    let alpha = config.get("alpha").and_then(|v| v.as_f64()).unwrap_or(0.2);
    let ctx = HealthContext {
        n_blocks: world.n_blocks,
        gamma,
        alpha,
        random_global_success: (!classes.is_empty()).then(|| baseline::global_success(&classes)),
        training_handling: Some(training_handling),
        training_episodes_counted: counted,
    };
    let lines = HealthLine::of(&health::check(metrics, &ctx), &ctx);
    let baseline = classes
        .into_iter()
        .map(|c| BaselineLine {
            class: c.class,
            success_rate: c.success_rate,
            episodes: c.episodes,
        })
        .collect();
    Ok((lines, baseline))
}

/// Throughput panels from a training run's `timing.csv` (the last row of each epoch counts);
/// none without the file or with a row that does not parse.
fn throughput_panels(path: &Path) -> Vec<crate::output::viz::LineChart> {
    use crate::output::viz::{LineChart, Series};
    let Ok(text) = std::fs::read_to_string(path) else {
        return Vec::new();
    };
    let mut rows: std::collections::BTreeMap<u32, (f64, f64)> = Default::default();
    for line in text.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let parsed = (|| {
            let epoch: u32 = f.first()?.parse().ok()?;
            let steps: f64 = f.get(3)?.parse().ok()?;
            let updates: f64 = f.get(4)?.parse().ok()?;
            Some((epoch, steps, updates))
        })();
        match parsed {
            Some((e, a, b)) => {
                rows.insert(e, (a, b));
            }
            None => return Vec::new(),
        }
    }
    if rows.is_empty() {
        return Vec::new();
    }
    let panel = |title: &str, pick: fn(&(f64, f64)) -> f64| LineChart {
        title: title.into(),
        x_label: String::new(),
        y_label: String::new(),
        y_range: None,
        series: vec![Series::new(
            "",
            rows.iter().map(|(e, r)| (f64::from(*e), pick(r))).collect(),
        )],
    };
    vec![
        panel("env steps per second (wall)", |r| r.0),
        panel("updates per second (wall)", |r| r.1),
    ]
}

/// The failure cases selected for rerun, and the verified ends of the trace's episodes (a case
/// that continues another episode is replayed after it).
struct FailureCases {
    cases: CaseSelection,
    ends: VerifiedEnds,
}

/// Streams the selected failure cases to rerun as `opts.rerun` says (default `default_file`);
/// what went where, or `None` with nothing to show or `--rerun off`.
fn stream_failures(
    config: &WorldConfig,
    trace_name: &str,
    stem: &str,
    default_file: &Path,
    opts: &ReportOptions,
    FailureCases { cases, ends }: FailureCases,
    progress: &dyn Progress,
) -> Result<Option<RerunCases>, rrd::RrdError> {
    let Some(sink) = opts.rerun.sink(default_file) else {
        return Ok(None);
    };
    if cases.is_empty() {
        // A stale file from an earlier report of this directory would mislead.
        if let RerunSink::File(p) = &sink {
            let _ = std::fs::remove_file(p);
        }
        progress.say("no failure cases for rerun");
        return Ok(None);
    }
    let mut scenes = Vec::new();
    let mut names = Vec::new();
    for (k, (kind, ep)) in cases.into_cases().into_iter().enumerate() {
        let (_, trajectory) = replay_episode_with(config, &ep, true, ends.of_predecessor(&ep));
        let Some(trajectory) = trajectory else {
            continue;
        };
        let root = format!(
            "failures/{k:02}_{}_ep{}",
            scene::path_part(kind.name()),
            ep.start.episode_id
        );
        // A case whose scene cannot be built is said and left out: the others still go.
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
            Err(e) => progress.warn(&format!("{trace_name}: {e}")),
        }
    }
    let refs: Vec<&scene::Scene> = scenes.iter().collect();
    let blueprint = rrd::tabs_blueprint(&refs, &names);
    let mut recorder = rrd::Recorder::open(&sink, &format!("failures-{stem}"), blueprint)?;
    for s in &scenes {
        recorder.log_scene(s)?;
    }
    progress.say(&recorder.finish()?);
    let destination = match &sink {
        RerunSink::File(p) if p == default_file => "failures.rrd".to_string(),
        RerunSink::File(p) => p.display().to_string(),
        RerunSink::Connect(url) => url.clone(),
        RerunSink::Spawn => "a spawned viewer".to_string(),
    };
    Ok(Some(RerunCases {
        destination,
        per_kind: opts.rerun_cases,
        episodes: scenes.iter().map(|s| s.episode_id).collect(),
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_training_runs_report_is_named_after_its_directory() {
        assert_eq!(run_name(Path::new("runs/s-rn-0/trace.mcap")), "s-rn-0");
        assert_eq!(
            run_name(Path::new("fixtures/s5-bottom-up.mcap")),
            "s5-bottom-up"
        );
        assert_eq!(run_name(Path::new("trace.mcap")), "trace");
    }
}
