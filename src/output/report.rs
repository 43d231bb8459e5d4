//! The verification report of one trace: what was read, what replayed bit for bit, where
//! anything parted, success per class from the re-simulated states, and the kind of every
//! failed episode ([`crate::analysis::eval::failure`], whose rules the report also carries). A pure
//! function of the trace and the episode outcomes; the writers below are its thin IO shell.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use serde::Serialize;

use crate::analysis::eval::{EpisodeOutcome, FailureKind};
use crate::analysis::replay::{Divergence, EpisodeVerdict};
use crate::sim::goals::SemanticClass;
use crate::trace::{DataLoss, Integrity, RunHeader};

/// Success of one class, replayed and recorded.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ClassSummary {
    pub class: String,
    pub phase: String,
    pub episodes: usize,
    /// From the replayed states.
    pub success_last_step: f64,
    pub success_ever: f64,
    /// From the end records (complete episodes only).
    pub recorded_success_last_step: f64,
    /// Episodes whose recorded and replayed success disagree.
    pub disagreements: usize,
    /// Failed episodes of the class by kind: every kind, in priority order.
    pub failures: Vec<FailureCount>,
    /// What the episodes did with the blocks ([`crate::analysis::eval::BlockHandling`]), over
    /// those that verified: how many, how many lifted a block at some step and how many had a
    /// block on another at some step.
    pub handled_episodes: usize,
    pub lifted_episodes: usize,
    pub stacked_episodes: usize,
}

impl ClassSummary {
    /// The share of verified episodes that lifted a block, and that stacked one (`None`
    /// without a verified episode).
    pub fn handling_shares(&self) -> Option<(f64, f64)> {
        let n = self.handled_episodes as f64;
        (self.handled_episodes > 0).then(|| {
            (
                self.lifted_episodes as f64 / n,
                self.stacked_episodes as f64 / n,
            )
        })
    }
}

/// How many episodes failed in one way.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FailureCount {
    pub kind: String,
    pub episodes: usize,
}

/// A failed episode and its kind.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FailedEpisode {
    pub episode_id: u64,
    pub phase: String,
    pub class: String,
    pub kind: String,
}

/// One classification rule, as written in [`crate::analysis::eval::failure`].
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FailureRule {
    pub kind: String,
    pub rule: String,
}

/// "P processes x W workers", with the MPI library when there is one.
fn training_layout(header: &crate::trace::pb::RunHeader) -> Option<String> {
    let processes = header.processes?;
    let workers = header.workers_per_process.unwrap_or(1);
    let plural = |n: u32, one: &str, many: &str| format!("{n} {}", if n == 1 { one } else { many });
    let mut s = format!(
        "{} x {}",
        plural(processes, "process", "processes"),
        plural(workers, "worker", "workers")
    );
    if !header.mpi_library.is_empty() {
        s.push_str(&format!(" (MPI: {})", header.mpi_library.trim()));
    }
    Some(s)
}

/// What a report says of a trace that another process is still writing.
pub const BEING_WRITTEN: &str = "another process is still writing this file: the episodes \
    complete when it was read are verified and reported, the rest is not there yet (report \
    again when the run ends)";

/// The whole verification result of a trace.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Summary {
    pub trace: String,
    /// What the report is called: the run's name (its directory's for `DIR/trace.mcap`), its
    /// agent and seed; the file's name until the caller names the run.
    pub title: String,
    pub format_version: u32,
    pub program: String,
    pub crate_version: String,
    pub crate_versions: Vec<(String, String)>,
    pub run_seed: u64,
    pub seeds: Vec<(String, u64)>,
    pub n_blocks: u32,
    pub created_by_command: String,
    /// Training runs: how the run's workers were laid out, for example "2 processes x 1
    /// worker (MPI: Open MPI v4.1.4, ...)"; `None` for other traces.
    pub training_layout: Option<String>,
    pub file_bytes: u64,
    pub chunks: u64,
    pub chunk_crcs_checked: u64,
    pub data_section_crc_checked: bool,
    pub summary_crc_checked: bool,
    pub episodes: usize,
    pub complete_episodes: usize,
    pub steps: u64,
    pub verified_episodes: usize,
    pub verified_steps: u64,
    pub divergences: Vec<Divergence>,
    pub data_loss: Option<String>,
    /// Another process was writing the file when it was read (a training run still going):
    /// the episodes complete by then are verified and reported, the rest is not there yet.
    pub being_written: bool,
    pub incomplete_episodes: Vec<u64>,
    pub classes: Vec<ClassSummary>,
    /// Every verified episode that failed at its last step, in trace order, with its kind.
    pub failed_episodes: Vec<FailedEpisode>,
    /// The rules that gave the kinds, in the order they are checked (the first that holds).
    pub failure_rules: Vec<FailureRule>,
    /// Everything replayed bit-exactly and nothing was lost.
    pub all_verified: bool,
    /// The failure cases streamed to rerun, when they were.
    pub rerun: Option<RerunCases>,
    /// A training run's health checks ([`crate::analysis::health`]), in rule order; empty for
    /// a demo.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub health: Vec<HealthLine>,
    /// The random policy's success per class on the run's world, which the health checks
    /// read; empty for a demo.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub random_baseline: Vec<BaselineLine>,
}

/// One health rule's verdict, as the report prints it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct HealthLine {
    pub rule: String,
    /// The rule in words, with the run's numbers.
    pub text: String,
    /// "fired", "passed" or "not checked".
    pub status: String,
    /// The epoch where it first fired.
    pub epoch: Option<u32>,
    /// What it saw there, or why it was not checked.
    pub detail: String,
}

impl HealthLine {
    pub fn of(
        findings: &[crate::analysis::health::HealthFinding],
        ctx: &crate::analysis::health::HealthContext,
    ) -> Vec<HealthLine> {
        use crate::analysis::health::HealthVerdict;
        findings
            .iter()
            .map(|f| {
                let (status, epoch, detail) = match &f.verdict {
                    HealthVerdict::Fired { epoch, detail } => {
                        ("fired", Some(*epoch), detail.clone())
                    }
                    HealthVerdict::Passed => ("passed", None, String::new()),
                    HealthVerdict::NotChecked { reason } => ("not checked", None, reason.clone()),
                };
                HealthLine {
                    rule: f.rule.name().to_string(),
                    text: f.rule.rule(ctx),
                    status: status.into(),
                    epoch,
                    detail,
                }
            })
            .collect()
    }

    /// "FIRED at epoch 9: ...", "passed", "not checked: ...".
    pub fn verdict(&self) -> String {
        match (self.status.as_str(), self.epoch) {
            ("fired", Some(e)) => format!("FIRED at epoch {e}: {}", self.detail),
            ("passed", _) => "passed".into(),
            _ => format!("not checked: {}", self.detail),
        }
    }
}

/// One class of the random-policy baseline.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct BaselineLine {
    pub class: String,
    pub success_rate: f64,
    pub episodes: usize,
}

/// Failure cases sent to rerun by the report.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RerunCases {
    /// The `.rrd` file (relative to the report) or the viewer they went to.
    pub destination: String,
    /// At most this many per failure kind (evaluation episodes, latest epochs first).
    pub per_kind: usize,
    /// The episodes shown, by id, in the order of their tabs.
    pub episodes: Vec<u64>,
}

/// Builds the summary. `outcomes` in trace order.
pub fn summarise(
    trace_name: &str,
    file_bytes: u64,
    header: &RunHeader,
    integrity: &Integrity,
    loss: Option<&DataLoss>,
    outcomes: &[EpisodeOutcome],
) -> Summary {
    let verdicts: Vec<&EpisodeVerdict> = outcomes.iter().map(|o| &o.verdict).collect();
    let mut classes: BTreeMap<(String, String), Vec<&EpisodeOutcome>> = BTreeMap::new();
    for o in outcomes.iter().filter(|o| o.verdict.complete) {
        classes
            .entry((
                o.verdict.phase.name().to_string(),
                o.verdict.goal_class.clone(),
            ))
            .or_default()
            .push(o);
    }
    let classes = classes
        .into_iter()
        .map(|((phase, class), os)| {
            let failures = FailureKind::ALL
                .iter()
                .map(|&k| FailureCount {
                    kind: k.name().to_string(),
                    episodes: os.iter().filter(|o| o.failure == Some(k)).count(),
                })
                .collect();
            let vs: Vec<&EpisodeVerdict> = os.iter().map(|o| &o.verdict).collect();
            let n = vs.len() as f64;
            let rate =
                |f: &dyn Fn(&EpisodeVerdict) -> bool| vs.iter().filter(|v| f(v)).count() as f64 / n;
            let handled: Vec<_> = os.iter().filter_map(|o| o.handling).collect();
            ClassSummary {
                handled_episodes: handled.len(),
                lifted_episodes: handled.iter().filter(|h| h.lifted_steps > 0).count(),
                stacked_episodes: handled.iter().filter(|h| h.stacked_steps > 0).count(),
                class,
                phase,
                episodes: vs.len(),
                success_last_step: rate(&|v| v.success_last_step),
                success_ever: rate(&|v| v.success_ever),
                recorded_success_last_step: rate(&|v| v.recorded_success_last_step == Some(true)),
                disagreements: vs
                    .iter()
                    .filter(|v| {
                        v.recorded_success_last_step != Some(v.success_last_step)
                            || v.recorded_success_ever != Some(v.success_ever)
                    })
                    .count(),
                failures,
            }
        })
        .collect::<Vec<ClassSummary>>();
    let mut classes = classes;
    // The evaluation classes in their canonical order (C1 ... S5), anything else after them.
    classes.sort_by_key(|c| (c.phase.clone(), class_rank(&c.class), c.class.clone()));
    let divergences: Vec<Divergence> = verdicts
        .iter()
        .filter_map(|v| v.divergence.clone())
        .collect();
    let incomplete: Vec<u64> = verdicts
        .iter()
        .filter(|v| !v.complete)
        .map(|v| v.episode_id)
        .collect();
    let verified_episodes = verdicts.iter().filter(|v| v.verified()).count();
    let failed_episodes = outcomes
        .iter()
        .filter_map(|o| {
            o.failure.map(|k| FailedEpisode {
                episode_id: o.verdict.episode_id,
                phase: o.verdict.phase.name().to_string(),
                class: o.verdict.goal_class.clone(),
                kind: k.name().to_string(),
            })
        })
        .collect();
    let failure_rules = FailureKind::ALL
        .iter()
        .map(|k| FailureRule {
            kind: k.name().to_string(),
            rule: k.rule().to_string(),
        })
        .collect();
    Summary {
        trace: trace_name.to_string(),
        title: trace_name.to_string(),
        format_version: header.format_version,
        program: header.program.clone(),
        crate_version: header.crate_version.clone(),
        crate_versions: header
            .crate_versions
            .iter()
            .map(|c| (c.name.clone(), c.version.clone()))
            .collect(),
        run_seed: header.run_seed,
        seeds: header
            .seeds
            .iter()
            .map(|s| (s.name.clone(), s.seed))
            .collect(),
        n_blocks: header.n_blocks,
        created_by_command: header.created_by_command.clone(),
        training_layout: training_layout(header),
        file_bytes,
        chunks: integrity.chunks,
        chunk_crcs_checked: integrity.chunk_crcs_checked,
        data_section_crc_checked: integrity.data_section_crc_checked,
        summary_crc_checked: integrity.summary_crc_checked,
        episodes: verdicts.len(),
        complete_episodes: verdicts.iter().filter(|v| v.complete).count(),
        steps: verdicts.iter().map(|v| v.steps_recorded as u64).sum(),
        verified_episodes,
        verified_steps: verdicts.iter().map(|v| v.steps_verified as u64).sum(),
        all_verified: divergences.is_empty() && loss.is_none() && incomplete.is_empty(),
        divergences,
        data_loss: loss.map(|l| {
            format!(
                "{} ({} of {} bytes readable)",
                l.reason, l.valid_up_to, l.file_len
            )
        }),
        being_written: false,
        incomplete_episodes: incomplete,
        classes,
        failed_episodes,
        failure_rules,
        rerun: None,
        health: Vec::new(),
        random_baseline: Vec::new(),
    }
}

fn class_rank(name: &str) -> usize {
    SemanticClass::from_name(name)
        .map(|c| c.index())
        .unwrap_or(usize::MAX)
}

/// The human summary printed by `autotelic-report`.
pub fn render_text(s: &Summary) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "trace      {} ({} bytes, format v{}, {} {})",
        s.trace, s.file_bytes, s.format_version, s.program, s.crate_version
    );
    let _ = writeln!(
        out,
        "integrity  {} chunks, {} chunk CRCs checked, data-section CRC {}, summary CRC {}",
        s.chunks,
        s.chunk_crcs_checked,
        yes(s.data_section_crc_checked),
        yes(s.summary_crc_checked)
    );
    let _ = writeln!(
        out,
        "episodes   {} ({} complete), {} steps",
        s.episodes, s.complete_episodes, s.steps
    );
    let _ = writeln!(
        out,
        "verified   {} of {} episodes bit-exact, {} of {} steps",
        s.verified_episodes, s.episodes, s.verified_steps, s.steps
    );
    let _ = writeln!(out, "mismatches {}", s.divergences.len());
    for d in &s.divergences {
        let _ = writeln!(out, "  diverged: {d}");
    }
    if s.being_written {
        let _ = writeln!(out, "being written  {BEING_WRITTEN}");
    }
    if let Some(loss) = &s.data_loss {
        let _ = writeln!(out, "data loss  {loss}");
    }
    if !s.incomplete_episodes.is_empty() {
        let _ = writeln!(out, "incomplete episodes {:?}", s.incomplete_episodes);
    }
    if !s.classes.is_empty() {
        let _ = writeln!(
            out,
            "{:10} {:8} {:>8} {:>10} {:>8} {:>10} {:>9} {:>7} {:>7}",
            "phase",
            "class",
            "episodes",
            "last-step",
            "ever",
            "recorded",
            "disagree",
            "lifted",
            "stacked"
        );
        for c in &s.classes {
            let (lifted, stacked) = match c.handling_shares() {
                Some((l, k)) => (format!("{l:.3}"), format!("{k:.3}")),
                None => ("-".into(), "-".into()),
            };
            let _ = writeln!(
                out,
                "{:10} {:8} {:>8} {:>10.3} {:>8.3} {:>10.3} {:>9} {:>7} {:>7}",
                c.phase,
                class_label(&c.class),
                c.episodes,
                c.success_last_step,
                c.success_ever,
                c.recorded_success_last_step,
                c.disagreements,
                lifted,
                stacked
            );
        }
    }
    render_failures(&mut out, s);
    render_health(&mut out, s);
    let _ = writeln!(
        out,
        "result     {}",
        if s.all_verified {
            "all verified"
        } else {
            "NOT verified (exit 3)"
        }
    );
    out
}

/// Failed episodes shown by id in the text, per kind; the JSON lists them all.
const IDS_SHOWN: usize = 12;

/// How a class is shown: a training goal outside every evaluation class (an empty class in
/// the data) reads "no class".
pub fn class_label(class: &str) -> &str {
    if class.is_empty() {
        "no class"
    } else {
        class
    }
}

/// The failure table (kind, episodes, per class, ids) and the rules, one line per kind.
fn render_failures(out: &mut String, s: &Summary) {
    if s.failed_episodes.is_empty() {
        let _ = writeln!(out, "failures   none");
        return;
    }
    let _ = writeln!(
        out,
        "failures   {} of {} verified episodes, by kind (the first rule that holds)",
        s.failed_episodes.len(),
        s.verified_episodes
    );
    let one_phase = s.classes.windows(2).all(|w| w[0].phase == w[1].phase);
    // The kind column as wide as the longest kind's name.
    let w = s
        .failure_rules
        .iter()
        .map(|r| r.kind.len())
        .max()
        .unwrap_or(4);
    let _ = writeln!(
        out,
        "  {:w$} {:>8}  {:18} ids",
        "kind", "episodes", "by class"
    );
    for rule in &s.failure_rules {
        let by_class: Vec<String> = s
            .classes
            .iter()
            .filter_map(|c| {
                let n = c.failures.iter().find(|f| f.kind == rule.kind)?.episodes;
                let class = class_label(&c.class);
                let name = if one_phase {
                    class.to_string()
                } else {
                    format!("{}/{class}", c.phase)
                };
                (n > 0).then(|| format!("{name} {n}"))
            })
            .collect();
        let ids: Vec<u64> = s
            .failed_episodes
            .iter()
            .filter(|f| f.kind == rule.kind)
            .map(|f| f.episode_id)
            .collect();
        let mut shown: Vec<String> = ids.iter().take(IDS_SHOWN).map(u64::to_string).collect();
        if ids.len() > IDS_SHOWN {
            shown.push(format!("... (+{} more)", ids.len() - IDS_SHOWN));
        }
        let line = format!(
            "  {:w$} {:>8}  {:18} {}",
            rule.kind,
            ids.len(),
            by_class.join(", "),
            shown.join(" ")
        );
        let _ = writeln!(out, "{}", line.trim_end());
    }
    let _ = writeln!(out, "rules");
    for (i, rule) in s.failure_rules.iter().enumerate() {
        let _ = writeln!(out, "  {:>2} {:w$} {}", i + 1, rule.kind, rule.rule);
    }
}

/// The random-policy baseline as "C1 0.100, C2 0.000, ...", with its episodes per class;
/// `None` without one.
pub fn baseline_cells(s: &Summary) -> Option<(usize, String)> {
    let first = s.random_baseline.first()?;
    let cells: Vec<String> = s
        .random_baseline
        .iter()
        .map(|b| format!("{} {:.3}", b.class, b.success_rate))
        .collect();
    Some((first.episodes, cells.join(", ")))
}

/// The health checks, one line per rule, and the random-policy baseline they read.
fn render_health(out: &mut String, s: &Summary) {
    if s.health.is_empty() {
        return;
    }
    let fired = s.health.iter().filter(|h| h.status == "fired").count();
    let _ = writeln!(
        out,
        "health     {fired} of {} rules fired (each at the first epoch it holds)",
        s.health.len()
    );
    let w = s.health.iter().map(|h| h.rule.len()).max().unwrap_or(4);
    for h in &s.health {
        let _ = writeln!(out, "  {:w$} {}", h.rule, h.verdict());
    }
    let _ = writeln!(out, "health rules");
    for h in &s.health {
        let _ = writeln!(out, "  {:w$} {}", h.rule, h.text);
    }
    if let Some((episodes, cells)) = baseline_cells(s) {
        let _ = writeln!(
            out,
            "random     random-policy success, {episodes} episodes per class: {cells}"
        );
    }
}

fn yes(b: bool) -> &'static str {
    if b {
        "ok"
    } else {
        "absent"
    }
}

/// Per-episode CSV: one row per episode, in trace order. `failure` is the kind of a verified
/// failed episode, empty otherwise.
pub fn episodes_csv(outcomes: &[EpisodeOutcome]) -> String {
    let mut out = String::from("episode_id,phase,goal_kind,goal_class,policy,epoch,steps_recorded,steps_verified,complete,verified,success_last_step,success_ever,recorded_success_last_step,recorded_success_ever,final_reward,failure,unmet_close,unmet_far,unmet_above,unmet_not_above,unmet_not_placed,lifted_steps,stacked_steps,stacked_at_end,divergence\n");
    for o in outcomes {
        let v = &o.verdict;
        let opt = |b: Option<bool>| b.map(|b| b.to_string()).unwrap_or_default();
        let div = v
            .divergence
            .as_ref()
            .map(|d| d.to_string().replace('"', "'"))
            .unwrap_or_default();
        let _ = writeln!(
            out,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},\"{}\"",
            v.episode_id,
            v.phase,
            v.goal_kind,
            csv_field(&v.goal_class),
            csv_field(&v.policy),
            v.epoch,
            v.steps_recorded,
            v.steps_verified,
            v.complete,
            v.verified(),
            v.success_last_step,
            v.success_ever,
            opt(v.recorded_success_last_step),
            opt(v.recorded_success_ever),
            v.final_reward,
            o.failure.map(|k| k.name()).unwrap_or_default(),
            unmet_fields(o.unmet),
            handling_fields(o.handling),
            div
        );
    }
    out
}

/// A verified episode's lifted and stacked step counts and whether it ended stacked (empty
/// fields otherwise).
fn handling_fields(h: Option<crate::analysis::eval::BlockHandling>) -> String {
    match h {
        Some(h) => format!(
            "{},{},{}",
            h.lifted_steps, h.stacked_steps, h.stacked_at_end
        ),
        None => ",,".into(),
    }
}

/// The five unmet-entry counts of a failure (empty fields otherwise).
fn unmet_fields(u: Option<crate::analysis::eval::UnmetEntries>) -> String {
    match u {
        Some(u) => format!(
            "{},{},{},{},{}",
            u.close, u.far, u.above, u.not_above, u.not_placed
        ),
        None => ",,,,".into(),
    }
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// Success of one class (or "global": the mean of the class rates) at one evaluation epoch,
/// replayed and recorded.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EpochClassRow {
    pub epoch: u32,
    pub class: String,
    pub episodes: usize,
    pub success_last_step: f64,
    pub success_ever: f64,
    /// From the end records.
    pub recorded_success_last_step: f64,
    /// Episodes whose recorded and replayed last-step success disagree.
    pub disagreements: usize,
    /// Mean reward at the last step (blocks whose goal entries match, or blocks placed):
    /// progress that success, all or nothing, does not show.
    pub final_reward: f64,
}

/// Per evaluation epoch (evaluation and demonstration episodes that verified), per class and
/// global, in epoch then class order.
pub fn epoch_table(outcomes: &[EpisodeOutcome]) -> Vec<EpochClassRow> {
    // (epoch, class) -> (n, last, ever, recorded, disagreements), reward sum
    let mut t: std::collections::BTreeMap<(u32, String), ([usize; 5], f64)> = Default::default();
    for o in outcomes {
        let v = &o.verdict;
        if !v.counts_as_evaluation() {
            continue;
        }
        let (e, reward) = t.entry((v.epoch, v.goal_class.clone())).or_default();
        let recorded = v.recorded_success_last_step.unwrap_or(false);
        e[0] += 1;
        e[1] += v.success_last_step as usize;
        e[2] += v.success_ever as usize;
        e[3] += recorded as usize;
        e[4] += (recorded != v.success_last_step) as usize;
        *reward += f64::from(v.final_reward);
    }
    let mut rows: Vec<EpochClassRow> = Vec::new();
    let mut epoch_rows: Vec<EpochClassRow> = Vec::new();
    let flush = |epoch_rows: &mut Vec<EpochClassRow>, rows: &mut Vec<EpochClassRow>| {
        if epoch_rows.is_empty() {
            return;
        }
        epoch_rows.sort_by_key(|r| (crate::sim::goals::class_order(&r.class), r.class.clone()));
        let k = epoch_rows.len() as f64;
        let mean = |f: fn(&EpochClassRow) -> f64| epoch_rows.iter().map(f).sum::<f64>() / k;
        let global = EpochClassRow {
            epoch: epoch_rows[0].epoch,
            class: "global".into(),
            episodes: epoch_rows.iter().map(|r| r.episodes).sum(),
            success_last_step: mean(|r| r.success_last_step),
            success_ever: mean(|r| r.success_ever),
            recorded_success_last_step: mean(|r| r.recorded_success_last_step),
            disagreements: epoch_rows.iter().map(|r| r.disagreements).sum(),
            final_reward: mean(|r| r.final_reward),
        };
        rows.append(epoch_rows);
        rows.push(global);
    };
    for ((epoch, class), ([n, last, ever, rec, dis], reward)) in t {
        if epoch_rows.first().is_some_and(|r| r.epoch != epoch) {
            flush(&mut epoch_rows, &mut rows);
        }
        let f = n as f64;
        epoch_rows.push(EpochClassRow {
            epoch,
            class,
            episodes: n,
            success_last_step: last as f64 / f,
            success_ever: ever as f64 / f,
            recorded_success_last_step: rec as f64 / f,
            disagreements: dis,
            final_reward: reward / f,
        });
    }
    flush(&mut epoch_rows, &mut rows);
    rows
}

/// Writes `summary.json` and `episodes.csv` into `dir` (created if needed); the tables go
/// through [`crate::output::tables`].
pub fn write_report(
    dir: &Path,
    summary: &Summary,
    outcomes: &[EpisodeOutcome],
) -> std::io::Result<()> {
    std::fs::create_dir_all(dir)?;
    let json = serde_json::to_string_pretty(summary).map_err(std::io::Error::other)?;
    std::fs::write(dir.join("summary.json"), json + "\n")?;
    std::fs::write(dir.join("episodes.csv"), episodes_csv(outcomes))?;
    Ok(())
}
