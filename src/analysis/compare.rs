//! Many runs at once: success per agent, epoch and class from the re-simulated evaluation
//! episodes of several traces, mean +- std over seeds, and Welch's t-test of every agent's
//! global success rate against a reference agent (the paper's stars, alpha 0.05).

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;

use serde::{Deserialize, Serialize};

use crate::analysis::eval::EpisodeOutcome;
use crate::analysis::stats::{mean_std, welch_t_test, Welch};
use crate::trace::RunHeader;

/// Significance level of the stars.
pub const ALPHA: f64 = 0.05;

/// One verified trace, reduced to what comparison needs.
#[derive(Clone, Debug)]
pub struct RunOutcomes {
    pub trace: String,
    /// e.g. "S-RN", "S-GN/combinations", "scripted:bottom-up".
    pub agent: String,
    pub seed: u64,
    pub outcomes: Vec<EpisodeOutcome>,
    /// A training trace's epochs that ended (their metrics record is in the trace): only their
    /// evaluations count, so a run stopped during an evaluation (by a time budget) is not
    /// judged on the classes it happened to evaluate before the stop. `None`: every
    /// evaluation counts (demo traces, which have no epochs).
    pub complete_epochs: Option<BTreeSet<u32>>,
    /// A training trace's per-epoch metrics records, in epoch order (none for a demo).
    pub metrics: Vec<crate::trace::EpochMetrics>,
}

/// The agent a run header describes: goal kind and architecture from its configuration, plus
/// the transfer scenario when there is one.
pub fn agent_name(header: &RunHeader) -> String {
    let config: serde_json::Value = serde_json::from_str(&header.config_json).unwrap_or_default();
    if is_demo(header) && config.get("policy").and_then(|s| s.as_str()) == Some("random") {
        return "random".into();
    }
    if let Some(strategy) = config.get("strategy").and_then(|s| s.as_str()) {
        return format!("scripted:{strategy}");
    }
    // The paper's spelling: S-GN, S-IN, S-RN, S-DS, S-Flat (an unknown name in capitals).
    let arch = match config
        .get("arch")
        .and_then(|a| a.as_str())
        .unwrap_or("unknown")
    {
        "flat" => "Flat".to_string(),
        other => other.to_uppercase(),
    };
    let kind = match config.get("goal_kind").and_then(|g| g.as_str()) {
        Some("continuous") => "C",
        _ => "S",
    };
    let agent = match config.get("scenario").and_then(|s| s.as_str()) {
        Some(s) if s != "none" => format!("{kind}-{arch}/{s}"),
        _ => format!("{kind}-{arch}"),
    };
    match config.get("label").and_then(|l| l.as_str()) {
        Some(label) if !label.is_empty() => format!("{agent} {label}"),
        _ => agent,
    }
}

/// Whether a run header is a demo's (`autotelic demo`: scripted or random actions, no
/// training epochs).
pub fn is_demo(header: &RunHeader) -> bool {
    let config: serde_json::Value = serde_json::from_str(&header.config_json).unwrap_or_default();
    // A training configuration has neither key; a scripted demo has always named its strategy.
    config.get("command").and_then(|c| c.as_str()) == Some("demo")
        || config.get("strategy").is_some()
}

/// An agent's name as [`agent_name`] spells it today: names written before the paper's
/// spelling ("S-FLAT", "C-FLAT/scenario-1 label") become "S-Flat", "C-Flat/scenario-1 label".
pub fn canonical_agent(name: &str) -> String {
    for kind in ["S-", "C-"] {
        if let Some(tail) = name.strip_prefix(kind).and_then(|r| r.strip_prefix("FLAT")) {
            if tail.is_empty() || tail.starts_with(['/', ' ']) {
                return format!("{kind}Flat{tail}");
            }
        }
    }
    name.to_string()
}

/// Success of one agent in one class at one epoch, over seeds.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ClassCell {
    pub agent: String,
    pub epoch: u32,
    pub class: String,
    pub mean: f64,
    pub std: f64,
    pub seeds: usize,
}

/// Global success (mean of the class rates) of one agent at one epoch, over seeds, with the
/// test against the reference agent at that epoch.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct GlobalRow {
    pub agent: String,
    pub epoch: u32,
    pub mean: f64,
    pub std: f64,
    pub seeds: usize,
    pub welch_vs_reference: Option<Welch>,
    /// Significantly different from the reference (p < 0.05).
    pub star: bool,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Comparison {
    pub reference: String,
    pub classes: Vec<ClassCell>,
    pub global: Vec<GlobalRow>,
    /// Per agent, every seed's global success at its own last evaluated epoch (runs stopped by
    /// a time budget end at different epochs), with the test against the reference's.
    pub last: Vec<LastRow>,
    /// How many of each seed's last evaluations [`Comparison::window`] averages.
    pub window_evals: usize,
    /// The window's last epoch: each seed's last evaluations at or before it (equal epochs
    /// for every run that reached it); `None`: each seed's own last evaluations (equal time,
    /// for runs stopped by a time budget).
    pub window_end_epoch: Option<u32>,
    /// Per agent and class (and "global"): each seed's mean success over its own last
    /// `window_evals` evaluated epochs, mean +- std over seeds, and the test against the
    /// reference's seeds on the same class. Steadier than one final evaluation.
    pub window: Vec<WindowRow>,
}

/// How many of each seed's last evaluations the window rows average (the paper's figures
/// smooth over evaluations; ten is the ablation study's choice).
pub const DEFAULT_WINDOW_EVALS: usize = 10;

/// One agent's success in one class ("global": the mean of the classes) over each seed's last
/// evaluations.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct WindowRow {
    pub agent: String,
    pub class: String,
    /// (seed, first epoch of the window, last epoch, mean success over the window's
    /// evaluations of this class).
    pub per_seed: Vec<(u64, u32, u32, f64)>,
    pub mean: f64,
    pub std: f64,
    pub welch_vs_reference: Option<Welch>,
    pub star: bool,
}

/// The final global success of one agent over seeds, each seed at its last evaluated epoch.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LastRow {
    pub agent: String,
    /// (seed, last epoch, global success there).
    pub per_seed: Vec<(u64, u32, f64)>,
    pub mean: f64,
    pub std: f64,
    pub welch_vs_reference: Option<Welch>,
    pub star: bool,
}

/// One run reduced to what a comparison reads: per evaluated epoch and class, how many
/// verified evaluation (or demo) episodes there were and how many succeeded at their last step,
/// from the replayed states. Each trace's report writes it (`run.json`), so runs verified apart
/// (on other machines, by other cluster jobs) are compared later without re-simulating them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunRates {
    /// The trace as it was given to the report.
    pub trace: String,
    pub agent: String,
    pub seed: u64,
    /// Ordered by epoch, then class.
    pub evaluations: Vec<EvalTally>,
}

/// The evaluation episodes of one class at one epoch.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalTally {
    pub epoch: u32,
    pub goal_class: String,
    pub episodes: u32,
    pub successes: u32,
}

impl RunRates {
    /// Tallies the verified evaluation (or demo) episodes of `run`, counting only its complete
    /// epochs when it has epochs.
    pub fn of(run: &RunOutcomes) -> RunRates {
        let mut tally: BTreeMap<(u32, String), (u32, u32)> = BTreeMap::new();
        for o in &run.outcomes {
            let v = &o.verdict;
            if !v.counts_as_evaluation() {
                continue;
            }
            if run
                .complete_epochs
                .as_ref()
                .is_some_and(|done| !done.contains(&v.epoch))
            {
                continue;
            }
            let e = tally.entry((v.epoch, v.goal_class.clone())).or_default();
            e.0 += 1;
            e.1 += v.success_last_step as u32;
        }
        RunRates {
            trace: run.trace.clone(),
            agent: run.agent.clone(),
            seed: run.seed,
            evaluations: tally
                .into_iter()
                .map(|((epoch, goal_class), (episodes, successes))| EvalTally {
                    epoch,
                    goal_class,
                    episodes,
                    successes,
                })
                .collect(),
        }
    }

    /// (epoch, class) -> last-step success rate. A tally without episodes (possible only in
    /// a hand-edited file) is left out rather than read as 0/0.
    pub fn rates(&self) -> BTreeMap<(u32, String), f64> {
        self.evaluations
            .iter()
            .filter(|t| t.episodes > 0)
            .map(|t| {
                (
                    (t.epoch, t.goal_class.clone()),
                    t.successes as f64 / t.episodes as f64,
                )
            })
            .collect()
    }
}

/// Per seed: (epoch, class) -> last-step success rate of the run's verified evaluation (or
/// demo) episodes, from the replayed states.
pub fn class_rates(run: &RunOutcomes) -> BTreeMap<(u32, String), f64> {
    RunRates::of(run).rates()
}

/// Groups runs by agent and compares them. `reference` names an agent (case-insensitive
/// match of the part before any '/', e.g. "gn" matches "S-GN"); the window rows average each
/// seed's last [`DEFAULT_WINDOW_EVALS`] evaluations.
pub fn compare(runs: &[RunRates], reference: &str) -> Comparison {
    compare_with_window(runs, reference, DEFAULT_WINDOW_EVALS, None)
}

/// Per seed and class ("global" too): the mean success over the seed's last `window`
/// evaluated epochs (at least 1; all of them when the seed has fewer), with that window's
/// first and last epoch. A class is averaged over the window's epochs that evaluated it;
/// "global" over the window's per-epoch means of the classes. Empty for a seed with no
/// evaluation.
fn window_means(
    rates: &BTreeMap<(u32, String), f64>,
    window: usize,
    end_epoch: Option<u32>,
) -> BTreeMap<String, (u32, u32, f64)> {
    let epochs: BTreeSet<u32> = rates
        .keys()
        .map(|(e, _)| *e)
        .filter(|&e| end_epoch.is_none_or(|end| e <= end))
        .collect();
    let kept: Vec<u32> = epochs
        .iter()
        .rev()
        .take(window.max(1))
        .rev()
        .copied()
        .collect();
    let (Some(&first), Some(&last)) = (kept.first(), kept.last()) else {
        return BTreeMap::new();
    };
    let mut per_class: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    let mut global = Vec::new();
    for &epoch in &kept {
        let at: Vec<(&String, f64)> = rates
            .iter()
            .filter(|((e, _), _)| *e == epoch)
            .map(|((_, c), &r)| (c, r))
            .collect();
        for &(c, r) in &at {
            per_class.entry(c.clone()).or_default().push(r);
        }
        global.push(at.iter().map(|x| x.1).sum::<f64>() / at.len() as f64);
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let mut out: BTreeMap<String, (u32, u32, f64)> = per_class
        .into_iter()
        .map(|(c, v)| (c, (first, last, mean(&v))))
        .collect();
    out.insert("global".to_string(), (first, last, mean(&global)));
    out
}

/// [`compare`] with the window rows over each seed's last `window_evals` evaluations, at or
/// before `window_end_epoch` when given.
pub fn compare_with_window(
    runs: &[RunRates],
    reference: &str,
    window_evals: usize,
    window_end_epoch: Option<u32>,
) -> Comparison {
    // agent -> seed -> (epoch, class) -> rate; BTreeMaps keep every output ordered.
    let mut by_agent: BTreeMap<String, BTreeMap<u64, BTreeMap<(u32, String), f64>>> =
        BTreeMap::new();
    for run in runs {
        by_agent
            .entry(run.agent.clone())
            .or_default()
            .insert(run.seed, run.rates());
    }
    let mut classes = Vec::new();
    // agent -> epoch -> per-seed global rates
    let mut globals: BTreeMap<String, BTreeMap<u32, Vec<f64>>> = BTreeMap::new();
    for (agent, seeds) in &by_agent {
        let mut cells: BTreeMap<(u32, String), Vec<f64>> = BTreeMap::new();
        for rates in seeds.values() {
            let mut per_epoch: BTreeMap<u32, Vec<f64>> = BTreeMap::new();
            for ((epoch, class), r) in rates {
                cells.entry((*epoch, class.clone())).or_default().push(*r);
                per_epoch.entry(*epoch).or_default().push(*r);
            }
            for (epoch, rs) in per_epoch {
                globals
                    .entry(agent.clone())
                    .or_default()
                    .entry(epoch)
                    .or_default()
                    .push(rs.iter().sum::<f64>() / rs.len() as f64);
            }
        }
        for ((epoch, class), rs) in cells {
            let (mean, std) = mean_std(&rs);
            classes.push(ClassCell {
                agent: agent.clone(),
                epoch,
                class,
                mean,
                std,
                seeds: rs.len(),
            });
        }
    }
    // The whole name ("S-RN paper"), else the first agent whose architecture ends with it
    // ("gn" for "S-GN").
    let ref_agent = by_agent
        .keys()
        .find(|a| a.eq_ignore_ascii_case(reference))
        .or_else(|| {
            by_agent.keys().find(|a| {
                a.split(['/', ' '])
                    .next()
                    .unwrap_or("")
                    .to_lowercase()
                    .ends_with(&reference.to_lowercase())
            })
        })
        .cloned()
        .unwrap_or_default();
    let mut global = Vec::new();
    for (agent, epochs) in &globals {
        for (epoch, rs) in epochs {
            let (mean, std) = mean_std(rs);
            let welch = if *agent == ref_agent {
                None
            } else {
                globals
                    .get(&ref_agent)
                    .and_then(|r| r.get(epoch))
                    .and_then(|reference| welch_t_test(rs, reference))
            };
            global.push(GlobalRow {
                agent: agent.clone(),
                epoch: *epoch,
                mean,
                std,
                seeds: rs.len(),
                star: welch.is_some_and(|w| w.significant(ALPHA)),
                welch_vs_reference: welch,
            });
        }
    }
    // Each seed at its own last epoch.
    let finals: BTreeMap<&String, Vec<(u64, u32, f64)>> = by_agent
        .iter()
        .map(|(agent, seeds)| {
            let v = seeds
                .iter()
                .filter_map(|(&seed, rates)| {
                    let last = rates.keys().map(|(e, _)| *e).max()?;
                    let at: Vec<f64> = rates
                        .iter()
                        .filter(|((e, _), _)| *e == last)
                        .map(|(_, &r)| r)
                        .collect();
                    Some((seed, last, at.iter().sum::<f64>() / at.len() as f64))
                })
                .collect();
            (agent, v)
        })
        .collect();
    let values = |v: &[(u64, u32, f64)]| v.iter().map(|x| x.2).collect::<Vec<f64>>();
    let last = finals
        .iter()
        .map(|(agent, per_seed)| {
            let (mean, std) = mean_std(&values(per_seed));
            let welch = if **agent == ref_agent {
                None
            } else {
                finals
                    .get(&ref_agent)
                    .and_then(|r| welch_t_test(&values(per_seed), &values(r)))
            };
            LastRow {
                agent: (*agent).clone(),
                per_seed: per_seed.clone(),
                mean,
                std,
                star: welch.is_some_and(|w| w.significant(ALPHA)),
                welch_vs_reference: welch,
            }
        })
        .collect();
    // Each seed over its own last evaluations, per class.
    let windows: BTreeMap<&String, BTreeMap<String, Vec<(u64, u32, u32, f64)>>> = by_agent
        .iter()
        .map(|(agent, seeds)| {
            let mut by_class: BTreeMap<String, Vec<(u64, u32, u32, f64)>> = BTreeMap::new();
            for (&seed, rates) in seeds {
                for (class, (first, last, m)) in window_means(rates, window_evals, window_end_epoch)
                {
                    by_class
                        .entry(class)
                        .or_default()
                        .push((seed, first, last, m));
                }
            }
            (agent, by_class)
        })
        .collect();
    let values = |v: &[(u64, u32, u32, f64)]| v.iter().map(|x| x.3).collect::<Vec<f64>>();
    let mut window = Vec::new();
    for (agent, by_class) in &windows {
        let mut classes: Vec<&String> = by_class.keys().collect();
        // "global" first, then the classes in the paper's order.
        classes.sort_by_key(|c| {
            (
                *c != "global",
                crate::sim::goals::class_order(c),
                (*c).clone(),
            )
        });
        for class in classes {
            let per_seed = &by_class[class];
            let (mean, std) = mean_std(&values(per_seed));
            let welch = if **agent == ref_agent {
                None
            } else {
                windows
                    .get(&ref_agent)
                    .and_then(|r| r.get(class))
                    .and_then(|r| welch_t_test(&values(per_seed), &values(r)))
            };
            window.push(WindowRow {
                agent: (*agent).clone(),
                class: class.clone(),
                per_seed: per_seed.clone(),
                mean,
                std,
                star: welch.is_some_and(|w| w.significant(ALPHA)),
                welch_vs_reference: welch,
            });
        }
    }
    Comparison {
        reference: ref_agent,
        classes,
        global,
        last,
        window_evals: window_evals.max(1),
        window_end_epoch,
        window,
    }
}

/// Welch's p as a table cell: "p = 0.0123", or "-" without a test.
fn p_text(welch: Option<Welch>) -> String {
    welch
        .map(|w| format!("p = {:.4}", w.p))
        .unwrap_or_else(|| "-".into())
}

/// The window rows as text: per agent, global then each class, mean +- std over seeds and
/// Welch's p against the reference.
pub fn render_window(c: &Comparison) -> String {
    let mut out = String::new();
    if c.window.is_empty() {
        return out;
    }
    let until = c
        .window_end_epoch
        .map(|e| format!(" up to epoch {e}"))
        .unwrap_or_default();
    let _ = writeln!(
        out,
        "agents over each seed's last {} evaluations{until} (success, mean +- std over seeds; * p < {ALPHA} against {})",
        c.window_evals,
        if c.reference.is_empty() { "no reference" } else { &c.reference }
    );
    let mut agent = "";
    for row in &c.window {
        if row.agent != agent {
            agent = &row.agent;
            let _ = writeln!(out, "  {agent}");
        }
        let p = p_text(row.welch_vs_reference);
        let _ = writeln!(
            out,
            "    {:10} {:.3} +- {:.3}  ({})  {}{}",
            row.class,
            row.mean,
            row.std,
            seeds_text(row.per_seed.len()),
            p,
            if row.star { " *" } else { "" }
        );
    }
    out
}

/// "1 seed", "3 seeds".
fn seeds_text(n: usize) -> String {
    if n == 1 {
        "1 seed".into()
    } else {
        format!("{n} seeds")
    }
}

/// The comparison at each agent's last epoch, as text.
pub fn render_comparison(c: &Comparison) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "agents (global success rate of each seed at its own last evaluated epoch, mean +- std; Welch's t-test against {})", if c.reference.is_empty() { "no reference" } else { &c.reference });
    for row in &c.last {
        let p = row
            .welch_vs_reference
            .map(|w| format!("t = {:.3}, dof = {:.2}, p = {:.4}", w.t, w.dof, w.p))
            .unwrap_or_else(|| "-".into());
        let seeds: Vec<String> = row
            .per_seed
            .iter()
            .map(|(s, e, g)| format!("seed {s} epoch {e}: {g:.3}"))
            .collect();
        let _ = writeln!(
            out,
            "  {:24} {:.3} +- {:.3}  {}{}\n    {}",
            row.agent,
            row.mean,
            row.std,
            p,
            if row.star { " *" } else { "" },
            seeds.join("; ")
        );
    }
    let _ = writeln!(out, "agents (global success rate at the curve's last epoch, mean +- std over the seeds that reached it; * p < {ALPHA} against {})", if c.reference.is_empty() { "no reference" } else { &c.reference });
    let mut last: BTreeMap<&str, &GlobalRow> = BTreeMap::new();
    for row in &c.global {
        last.insert(&row.agent, row);
    }
    for row in last.values() {
        let p = p_text(row.welch_vs_reference);
        let _ = writeln!(
            out,
            "  {:24} epoch {:>4}  {:.3} +- {:.3}  ({})  {}{}",
            row.agent,
            row.epoch,
            row.mean,
            row.std,
            seeds_text(row.seeds),
            p,
            if row.star { " *" } else { "" }
        );
    }
    out.push_str(&render_window(c));
    out
}

/// One row of the paper's transfer tables: an agent's success on a scenario's held-out test
/// classes at its last evaluated epoch, mean +- std over seeds.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TransferRow {
    /// The agent without its scenario suffix ("S-GN").
    pub agent: String,
    /// The paper's scenario number, 1..=3.
    pub scenario: u8,
    pub epoch: u32,
    /// Scenario global SR: per seed, the mean of the test classes' rates; then over seeds.
    pub global_mean: f64,
    pub global_std: f64,
    /// (class, mean, std) per test class.
    pub classes: Vec<(String, f64, f64)>,
    pub seeds: usize,
}

/// The transfer tables (the paper's Tables 2 and 3) of every transfer agent in `runs`: agents
/// named "<agent>/combinations" give scenario 1, "<agent>/pyramids-and-stacks" scenarios 2
/// and 3 (the same runs).
pub fn transfer_rows(runs: &[RunRates]) -> Vec<TransferRow> {
    use crate::sim::goals::paper_test_classes;
    use crate::sim::goals::TransferScenario;
    let mut out = Vec::new();
    let mut by_agent: BTreeMap<&str, Vec<&RunRates>> = BTreeMap::new();
    for r in runs {
        by_agent.entry(&r.agent).or_default().push(r);
    }
    for (agent, group) in by_agent {
        let Some((base, scenario)) = agent.split_once('/') else {
            continue;
        };
        // "S-GN/combinations paper": the scenario, then the run's label.
        let (scenario, label) = scenario.split_once(' ').unwrap_or((scenario, ""));
        let base = if label.is_empty() {
            base.to_string()
        } else {
            format!("{base} {label}")
        };
        let base = base.as_str();
        let scenario = match scenario {
            "combinations" => TransferScenario::Combinations,
            "pyramids-and-stacks" => TransferScenario::PyramidsAndStacks,
            _ => continue,
        };
        let rates: Vec<BTreeMap<(u32, String), f64>> = group.iter().map(|r| r.rates()).collect();
        let Some(epoch) = rates
            .iter()
            .filter_map(|r| r.keys().map(|(e, _)| *e).max())
            .min()
        else {
            continue;
        };
        for &number in scenario.paper_scenarios() {
            let classes: Vec<&str> = paper_test_classes(number)
                .iter()
                .map(|c| c.name())
                .collect();
            let per_seed: Vec<Vec<f64>> = rates
                .iter()
                .map(|r| {
                    classes
                        .iter()
                        .filter_map(|c| r.get(&(epoch, c.to_string())).copied())
                        .collect()
                })
                .filter(|v: &Vec<f64>| v.len() == classes.len())
                .collect();
            if per_seed.is_empty() {
                continue;
            }
            let globals: Vec<f64> = per_seed
                .iter()
                .map(|v| v.iter().sum::<f64>() / v.len() as f64)
                .collect();
            let (global_mean, global_std) = mean_std(&globals);
            let class_stats = classes
                .iter()
                .enumerate()
                .map(|(k, c)| {
                    let v: Vec<f64> = per_seed.iter().map(|s| s[k]).collect();
                    let (m, sd) = mean_std(&v);
                    (c.to_string(), m, sd)
                })
                .collect();
            out.push(TransferRow {
                agent: base.to_string(),
                scenario: number,
                epoch,
                global_mean,
                global_std,
                classes: class_stats,
                seeds: per_seed.len(),
            });
        }
    }
    out.sort_by(|a, b| (a.scenario, &a.agent).cmp(&(b.scenario, &b.agent)));
    out
}

/// The transfer tables as Markdown: Table 2 (scenario global SR per agent) and Table 3 (per
/// class).
pub fn render_transfer(rows: &[TransferRow]) -> String {
    let mut out = String::new();
    if rows.is_empty() {
        return out;
    }
    let mut agents: Vec<&str> = rows.iter().map(|r| r.agent.as_str()).collect();
    agents.sort();
    agents.dedup();
    let cell = |agent: &str, scenario: u8| {
        rows.iter()
            .find(|r| r.agent == agent && r.scenario == scenario)
            .map(|r| {
                format!(
                    "{:.2} +- {:.2} ({} seeds, epoch {})",
                    r.global_mean, r.global_std, r.seeds, r.epoch
                )
            })
            .unwrap_or_else(|| "-".into())
    };
    let _ = writeln!(
        out,
        "Transfer, global success rate of the held-out test classes:\n"
    );
    let _ = writeln!(
        out,
        "| agent | scenario 1 | scenario 2 | scenario 3 |\n| --- | --- | --- | --- |"
    );
    for a in &agents {
        let _ = writeln!(
            out,
            "| {a} | {} | {} | {} |",
            cell(a, 1),
            cell(a, 2),
            cell(a, 3)
        );
    }
    let _ = writeln!(out, "\nTransfer, per class:\n");
    let _ = write!(out, "| class |");
    for a in &agents {
        let _ = write!(out, " {a} |");
    }
    let _ = writeln!(out, "\n|{}", " --- |".repeat(agents.len() + 1));
    for number in 1..=3u8 {
        let mut classes: Vec<&str> = Vec::new();
        for r in rows.iter().filter(|r| r.scenario == number) {
            for (c, _, _) in &r.classes {
                if !classes.contains(&c.as_str()) {
                    classes.push(c);
                }
            }
        }
        for c in classes {
            let _ = write!(out, "| {number}: {c} |");
            for a in &agents {
                let v = rows
                    .iter()
                    .find(|r| &r.agent == a && r.scenario == number)
                    .and_then(|r| r.classes.iter().find(|(k, _, _)| k == c))
                    .map(|(_, m, s)| format!("{m:.2} +- {s:.2}"))
                    .unwrap_or_else(|| "-".into());
                let _ = write!(out, " {v} |");
            }
            out.push('\n');
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analysis::replay::EpisodeVerdict;

    fn tallied(runs: &[RunOutcomes]) -> Vec<RunRates> {
        runs.iter().map(RunRates::of).collect()
    }

    fn outcome(epoch: u32, class: &str, success: bool) -> EpisodeOutcome {
        EpisodeOutcome {
            verdict: EpisodeVerdict {
                episode_id: 0,
                phase: crate::trace::Phase::Eval,
                goal_kind: "semantic".into(),
                goal_class: class.into(),
                policy: String::new(),
                epoch,
                steps_recorded: 1,
                steps_verified: 1,
                complete: true,
                divergence: None,
                success_last_step: success,
                success_ever: success,
                recorded_success_last_step: Some(success),
                recorded_success_ever: Some(success),
                final_reward: 0.0,
                final_positions: Vec::new(),
                goal_key: 0,
                verified_end: None,
            },
            failure: None,
            unmet: None,
            handling: None,
        }
    }

    /// A run whose C1 succeeds `c1` times of 4 and S2 `s2` times of 4 at epoch 3.
    fn run(agent: &str, seed: u64, c1: usize, s2: usize) -> RunOutcomes {
        let mut outcomes = Vec::new();
        for i in 0..4 {
            outcomes.push(outcome(3, "C1", i < c1));
            outcomes.push(outcome(3, "S2", i < s2));
        }
        RunOutcomes {
            trace: format!("{agent}-{seed}"),
            agent: agent.into(),
            seed,
            outcomes,
            complete_epochs: None,
            metrics: Vec::new(),
        }
    }

    /// A run evaluated at `epochs`, C1 succeeding `c1(epoch)` times of 4 and S2 never.
    fn run_over(agent: &str, seed: u64, epochs: &[u32], c1: impl Fn(u32) -> usize) -> RunOutcomes {
        let mut outcomes = Vec::new();
        for &e in epochs {
            for i in 0..4 {
                outcomes.push(outcome(e, "C1", i < c1(e)));
                outcomes.push(outcome(e, "S2", false));
            }
        }
        RunOutcomes {
            trace: format!("{agent}-{seed}"),
            agent: agent.into(),
            seed,
            outcomes,
            complete_epochs: None,
            metrics: Vec::new(),
        }
    }

    #[test]
    fn the_window_averages_each_seeds_own_last_evaluations() {
        // Seeds stopped at different epochs: each is averaged over its own last 2.
        let runs = vec![
            run_over("S-RN paper", 0, &[0, 1, 2, 3], |e| e as usize), // C1 0, .25, .5, .75
            run_over("S-RN paper", 1, &[0, 1, 2], |e| e as usize + 1), // .25, .5, .75
            run_over("S-RN before", 0, &[0, 1, 2, 3, 4, 5], |_| 0),
            run_over("S-RN before", 1, &[0, 1], |_| 1),
        ];
        let c = compare_with_window(&tallied(&runs), "S-RN paper", 2, None);
        assert_eq!(c.window_evals, 2);
        let row = |agent: &str, class: &str| {
            c.window
                .iter()
                .find(|r| r.agent == agent && r.class == class)
                .unwrap()
                .clone()
        };
        let paper_c1 = row("S-RN paper", "C1");
        assert_eq!(paper_c1.per_seed, vec![(0, 2, 3, 0.625), (1, 1, 2, 0.625)]);
        assert!(paper_c1.welch_vs_reference.is_none());
        let paper_global = row("S-RN paper", "global");
        assert_eq!(
            paper_global.per_seed[0],
            (0, 2, 3, 0.3125),
            "C1 and S2 averaged"
        );
        let before_c1 = row("S-RN before", "C1");
        assert_eq!(before_c1.per_seed, vec![(0, 4, 5, 0.0), (1, 0, 1, 0.25)]);
        assert_eq!(
            before_c1.welch_vs_reference,
            crate::analysis::stats::welch_t_test(&[0.0, 0.25], &[0.625, 0.625])
        );
        // S2 is zero in every seed of both: no test (no variance), no star.
        assert!(row("S-RN before", "S2").welch_vs_reference.is_none());
        assert!(!row("S-RN before", "S2").star);
        // "global" comes first within an agent.
        let first = c.window.iter().find(|r| r.agent == "S-RN before").unwrap();
        assert_eq!(first.class, "global");
        let text = render_comparison(&c);
        assert!(text.contains("last 2 evaluations"), "{text}");
        // At equal epochs: the last 2 evaluations up to epoch 2 (seed 1 of "before" stopped
        // at epoch 1 and averages what it has).
        let c = compare_with_window(&tallied(&runs), "S-RN paper", 2, Some(2));
        let paper_c1 = c
            .window
            .iter()
            .find(|r| r.agent == "S-RN paper" && r.class == "C1")
            .unwrap();
        assert_eq!(paper_c1.per_seed, vec![(0, 1, 2, 0.375), (1, 1, 2, 0.625)]);
        let before_c1 = c
            .window
            .iter()
            .find(|r| r.agent == "S-RN before" && r.class == "C1")
            .unwrap();
        assert_eq!(before_c1.per_seed, vec![(0, 1, 2, 0.0), (1, 0, 1, 0.25)]);
        assert!(render_comparison(&c).contains("up to epoch 2"));
        // The default window is ten evaluations.
        assert_eq!(
            compare(&tallied(&runs), "S-RN paper").window_evals,
            DEFAULT_WINDOW_EVALS
        );
    }

    #[test]
    fn means_over_seeds_and_the_test_against_the_reference() {
        let runs = vec![
            run("S-GN", 0, 4, 3),
            run("S-GN", 1, 4, 4),
            run("S-GN", 2, 3, 4),
            run("S-DS", 0, 1, 0),
            run("S-DS", 1, 2, 0),
            run("S-DS", 2, 1, 1),
        ];
        let c = compare(&tallied(&runs), "gn");
        assert_eq!(c.reference, "S-GN");
        let gn_c1 = c
            .classes
            .iter()
            .find(|x| x.agent == "S-GN" && x.class == "C1")
            .unwrap();
        assert!((gn_c1.mean - 11.0 / 12.0).abs() < 1e-12 && gn_c1.seeds == 3);
        // Global per seed: GN 0.875, 1.0, 0.875; DS 0.125, 0.25, 0.25.
        let ds = c.global.iter().find(|g| g.agent == "S-DS").unwrap();
        let w = crate::analysis::stats::welch_t_test(&[0.125, 0.25, 0.25], &[0.875, 1.0, 0.875])
            .unwrap();
        assert_eq!(ds.welch_vs_reference, Some(w));
        assert!(ds.star);
        assert!(c
            .global
            .iter()
            .find(|g| g.agent == "S-GN")
            .unwrap()
            .welch_vs_reference
            .is_none());
        let text = render_comparison(&c);
        assert!(text.contains("S-DS") && text.contains(" *"), "{text}");
    }

    #[test]
    fn labelled_runs_are_agents_of_their_own_and_a_label_can_be_the_reference() {
        let header = |label: &str| RunHeader {
            config_json: serde_json::json!({"arch": "rn", "goal_kind": "semantic",
                "scenario": "none", "label": label})
            .to_string(),
            ..RunHeader::default()
        };
        assert_eq!(agent_name(&header("")), "S-RN");
        assert_eq!(agent_name(&header("paper")), "S-RN paper");
        for (old, now) in [
            ("S-FLAT", "S-Flat"),
            ("C-FLAT/scenario-1 x", "C-Flat/scenario-1 x"),
            ("S-FLAT before", "S-Flat before"),
            ("S-FLATTER", "S-FLATTER"),
            ("S-RN", "S-RN"),
            ("scripted:bottom-up", "scripted:bottom-up"),
        ] {
            assert_eq!(canonical_agent(old), now);
        }
        let runs = vec![
            run("S-RN paper", 0, 4, 3),
            run("S-RN paper", 1, 4, 4),
            run("S-RN fresh", 0, 1, 0),
            run("S-RN fresh", 1, 2, 0),
        ];
        let c = compare(&tallied(&runs), "s-rn paper");
        assert_eq!(c.reference, "S-RN paper");
        let fresh = c.global.iter().find(|g| g.agent == "S-RN fresh").unwrap();
        assert!(fresh.welch_vs_reference.is_some());
        // The architecture alone still finds an agent of it.
        assert!(compare(&tallied(&runs), "rn").reference.starts_with("S-RN"));
    }

    #[test]
    fn an_epoch_cut_short_during_its_evaluation_does_not_count() {
        // A run stopped by its time budget while evaluating epoch 1: only C1 of it was
        // evaluated, and it must not stand for the epoch.
        let mut r = run("S-RN", 0, 1, 0);
        for o in r.outcomes.iter_mut() {
            o.verdict.epoch = 0;
        }
        let mut cut = r.outcomes[0].clone();
        cut.verdict.epoch = 1;
        cut.verdict.success_last_step = true;
        r.outcomes.push(cut);
        r.complete_epochs = Some([0].into_iter().collect());
        let rates = class_rates(&r);
        assert!(rates.keys().all(|(epoch, _)| *epoch == 0), "{rates:?}");
        r.complete_epochs = None;
        assert!(class_rates(&r).keys().any(|(epoch, _)| *epoch == 1));
    }

    #[test]
    fn final_rows_take_each_seed_at_its_own_last_epoch() {
        let at = |agent: &str, seed: u64, epoch: u32, wins: usize| RunOutcomes {
            trace: String::new(),
            agent: agent.into(),
            seed,
            outcomes: (0..4)
                .flat_map(|k| [outcome(0, "C1", false), outcome(epoch, "C1", k < wins)])
                .collect(),
            complete_epochs: None,
            metrics: Vec::new(),
        };
        let runs = vec![
            at("S-RN", 0, 60, 4),
            at("S-RN", 1, 65, 3),
            at("S-RN", 2, 61, 4),
            at("S-Flat", 0, 108, 0),
            at("S-Flat", 1, 110, 1),
            at("S-Flat", 2, 99, 0),
        ];
        let c = compare(&tallied(&runs), "rn");
        let flat = c.last.iter().find(|r| r.agent == "S-Flat").unwrap();
        assert_eq!(
            flat.per_seed,
            vec![(0, 108, 0.0), (1, 110, 0.25), (2, 99, 0.0)]
        );
        assert!(flat.star, "{:?}", flat.welch_vs_reference);
        let rn = c.last.iter().find(|r| r.agent == "S-RN").unwrap();
        assert!((rn.mean - 11.0 / 12.0).abs() < 1e-12 && rn.welch_vs_reference.is_none());
    }

    #[test]
    fn transfer_tables_average_the_held_out_classes_per_seed() {
        let held = |agent: &str, seed: u64, rate: [usize; 3]| {
            let mut outcomes = Vec::new();
            for (class, r) in ["P3", "P3&S2", "S3"].iter().zip(rate) {
                for k in 0..4 {
                    outcomes.push(outcome(4, class, k < r));
                }
            }
            RunOutcomes {
                trace: format!("{agent}{seed}"),
                agent: agent.into(),
                seed,
                outcomes,
                complete_epochs: None,
                metrics: Vec::new(),
            }
        };
        let runs = vec![
            held("S-GN/pyramids-and-stacks", 0, [4, 2, 1]),
            held("S-GN/pyramids-and-stacks", 1, [2, 2, 3]),
            held("S-GN", 0, [4, 4, 4]),
        ];
        let rows = transfer_rows(&tallied(&runs));
        assert_eq!(rows.len(), 2, "scenarios 2 and 3 from one run: {rows:?}");
        let s2 = &rows[0];
        assert_eq!(
            (s2.agent.as_str(), s2.scenario, s2.epoch, s2.seeds),
            ("S-GN", 2, 4, 2)
        );
        // Seed 0: (1.0 + 0.5) / 2 = 0.75; seed 1: (0.5 + 0.5) / 2 = 0.5.
        assert!((s2.global_mean - 0.625).abs() < 1e-12);
        let s3 = &rows[1];
        assert_eq!(s3.scenario, 3);
        assert!((s3.global_mean - 0.5).abs() < 1e-12, "S3: 0.25 and 0.75");
        let text = render_transfer(&rows);
        assert!(text.contains("| S-GN | - | 0.62 +- 0.18"), "{text}");
        assert!(text.contains("| 3: S3 | 0.50 +- 0.35 |"), "{text}");
    }

    #[test]
    fn unverified_and_training_episodes_do_not_count() {
        let mut r = run("S-RN", 0, 4, 4);
        r.outcomes[0].verdict.divergence = Some(crate::analysis::replay::Divergence {
            episode_id: 0,
            step: Some(1),
            quantity: "reward".into(),
            recorded: String::new(),
            replayed: String::new(),
        });
        r.outcomes[1].verdict.phase = crate::trace::Phase::Train;
        let rates = class_rates(&r);
        assert_eq!(rates[&(3, "C1".to_string())], 1.0);
        assert_eq!(rates[&(3, "S2".to_string())], 1.0);
    }
}
