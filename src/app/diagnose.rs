//! `autotelic-report diagnose TRACE...`: verify every trace (writing each one's report), find
//! the seeds that part from the others ([`crate::analysis::diagnose`]) and set each one's first
//! failed episode beside another seed's success in rerun.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use super::report::{verify_traces, ReportOptions};
use super::{write_files, Completion, Error, Progress};
use crate::analysis::diagnose::{self, Case, Departure, Diagnosis};
use crate::analysis::eval::FailureKind;
use crate::analysis::replay::{
    replay_episode_after, replay_episode_with, world_config, VerifiedEnds,
};
use crate::output::viz::rrd::{self, RerunSink, RerunTarget};
use crate::output::viz::scene;
use crate::sim::world::WorldConfig;
use crate::trace::{Episode, TraceReader};

/// How seeds are diagnosed.
#[derive(Clone, Debug)]
pub struct DiagnoseOptions {
    /// Directory for diagnosis.json, diagnosis.txt and diagnosis.rrd.
    pub out: PathBuf,
    /// Replay threads (default: all cores).
    pub jobs: Option<usize>,
    /// Where the side-by-sides go (default `OUT/diagnosis.rrd`).
    pub rerun: RerunTarget,
    /// Healthy runs to compare every seed against instead of the other seeds.
    pub reference_runs: Vec<PathBuf>,
}

/// Verifies every trace as `autotelic-report` does (each report in `reports/<run name>`), then
/// diagnoses the runs and writes the diagnosis.
pub fn diagnose(
    traces: &[PathBuf],
    opts: &DiagnoseOptions,
    progress: &dyn Progress,
) -> Result<Completion, Error> {
    // Before the replays, which can take long.
    super::check_output_dir(&opts.out)?;
    let report = ReportOptions {
        jobs: opts.jobs,
        ..ReportOptions::default()
    };
    let (runs, mut completion) = verify_traces(traces, None, &report, progress)?;
    let d = if opts.reference_runs.is_empty() {
        diagnose::diagnose(&runs)
    } else {
        let (reference, c) = verify_traces(&opts.reference_runs, None, &report, progress)?;
        completion.absorb(c);
        if reference.is_empty() {
            completion.fail(
                Error::Failed("no reference run could be read".into()),
                progress,
            );
            return Ok(completion);
        }
        diagnose::diagnose_against(&runs, &reference)
    };
    let text = diagnose::render(&d);
    progress.say(text.trim_end());
    let json = serde_json::to_string_pretty(&d).expect("a diagnosis serialises") + "\n";
    if let Err(e) = write_files(
        &opts.out,
        &[("diagnosis.txt", text), ("diagnosis.json", json)],
        progress,
    ) {
        completion.fail(e, progress);
    }
    if let Some(sink) = opts.rerun.sink(&opts.out.join("diagnosis.rrd")) {
        if let Err(e) = stream_side_by_sides(&d, &sink, progress) {
            completion.fail(e, progress);
        }
    }
    Ok(completion)
}

/// The world configuration of the trace at `path`, its episodes `ids` and the verified ends of
/// the episodes they continue: the trace is streamed once, and once more for each link of a
/// chain the first pass passed before it knew it was wanted (a continued episode is replayed
/// only after the one it continues, `replay::VerifiedEnd`).
fn fetch_episodes(
    path: &Path,
    ids: &BTreeSet<u64>,
) -> Result<(WorldConfig, BTreeMap<u64, Episode>, VerifiedEnds), Error> {
    let reader = TraceReader::open(path).map_err(|e| Error::trace(path, e))?;
    let config = world_config(reader.header()).map_err(|source| Error::Header {
        path: path.to_path_buf(),
        source,
    })?;
    let mut found: BTreeMap<u64, Episode> = BTreeMap::new();
    let mut wanted = ids.clone();
    while !wanted.is_empty() {
        let reader = TraceReader::open(path).map_err(|e| Error::trace(path, e))?;
        let mut pass = 0;
        for ep in reader.episodes() {
            let ep = ep.map_err(|e| Error::trace(path, e))?;
            if wanted.contains(&ep.start.episode_id) {
                found.insert(ep.start.episode_id, ep);
                pass += 1;
                if pass == wanted.len() {
                    break;
                }
            }
        }
        // The episodes continued by those found, not read yet; none new ends the chains (an
        // episode the trace does not hold is then said by its replay).
        let next: BTreeSet<u64> = found
            .values()
            .filter_map(|ep| ep.start.continues_episode)
            .filter(|id| !found.contains_key(id) && !wanted.contains(id))
            .collect();
        wanted = next;
    }
    // The continued ones, oldest first: a chain's earlier links are replayed before its later.
    let continued: BTreeSet<u64> = found
        .values()
        .filter_map(|ep| ep.start.continues_episode)
        .collect();
    let mut ends = VerifiedEnds::default();
    for ep in continued.iter().filter_map(|id| found.get(id)) {
        let verdict = replay_episode_after(&config, ep, ends.of_predecessor(ep));
        ends.record(&verdict);
    }
    Ok((config, found, ends))
}

/// Streams, per departure with a contrast, its first failed episode beside the other seed's
/// success, one tab each.
fn stream_side_by_sides(
    d: &Diagnosis,
    sink: &RerunSink,
    progress: &dyn Progress,
) -> Result<(), Error> {
    let pairs: Vec<(&Departure, &Case, &str, u64)> = d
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
        progress
            .say("no side-by-side for rerun: no departing seed has both a failure and a contrast");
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
    let mut ends = BTreeMap::new();
    let mut episodes: BTreeMap<(&str, u64), Episode> = BTreeMap::new();
    for (trace, ids) in &wanted {
        let (config, found, trace_ends) = fetch_episodes(Path::new(trace), ids)?;
        configs.insert(*trace, config);
        ends.insert(*trace, trace_ends);
        for (id, ep) in found {
            episodes.insert((trace, id), ep);
        }
    }
    let mut scenes = Vec::new();
    let mut names = Vec::new();
    for (k, (p, case, trace, ok_id)) in pairs.iter().enumerate() {
        let failing = FailureKind::from_name(&case.kind);
        let mut side = Vec::new();
        for (which, tr, id, kind) in [
            ("failing", p.trace.as_str(), case.episode_id, failing),
            ("succeeding", *trace, *ok_id, None),
        ] {
            let missing = |what: &str| Error::Failed(format!("{tr}: episode {id} {what}"));
            let ep = episodes
                .get(&(tr, id))
                .ok_or_else(|| missing("not found"))?;
            let continued = ends[tr].of_predecessor(ep);
            let (_, trajectory) = replay_episode_with(&configs[tr], ep, true, continued);
            let trajectory = trajectory.ok_or_else(|| missing("does not replay"))?;
            let root = format!("diagnose/{k:02}/{which}");
            let mut s = scene::build(&root, tr, ep, &trajectory, kind)
                .map_err(|e| Error::Failed(format!("{tr}: {e}")))?;
            if which == "failing" {
                // The ranked signals, in the failing side's log at its first step.
                let head = format!(
                    "signals that part with seed {} (epochs {} on; score: gap in the others' std)",
                    p.seed, p.epoch
                );
                for (i, text) in std::iter::once(head)
                    .chain(diagnose::signal_lines(p))
                    .enumerate()
                {
                    s.notes.insert(
                        i,
                        scene::Note {
                            step: 0,
                            level: scene::NoteLevel::Warn,
                            text,
                        },
                    );
                }
            }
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
    let rerun = Error::Viewer;
    let refs: Vec<(&scene::Scene, &scene::Scene)> = scenes.iter().map(|(a, b)| (a, b)).collect();
    let blueprint = rrd::side_by_side_blueprint(&refs, &names);
    let mut recorder = rrd::Recorder::open(sink, "diagnosis", blueprint).map_err(rerun)?;
    for (a, b) in &scenes {
        recorder.log_scene(a).map_err(rerun)?;
        recorder.log_scene(b).map_err(rerun)?;
    }
    progress.say(&recorder.finish().map_err(rerun)?);
    Ok(())
}
