//! Diagnosing failed seeds: among the runs of one agent, the seeds whose success curves fall
//! outside the others', where they part, and the first failure cases that differ.
//!
//! The rule, per agent, class and evaluation epoch, for a seed with value `x` (last-step success
//! rate of the class, from the re-simulated episodes) against the other seeds' values (mean `m`,
//! sample std `s`): the seed is *outside* when `|x - m| >= max(MIN_GAP, K * s)`. A seed *parts*
//! at the first epoch from which it is outside in at least one class at that epoch and at the
//! next evaluated epoch too (or at the last epoch), so a single noisy evaluation does not count.
//! Agents need at least 3 seeds; with fewer, a reference run (`--reference-run`, any number of
//! traces) takes the other seeds' place, and every seed is compared against it.
//!
//! For each seed that parts, the signals that part with it are ranked ([`SignalGap`]): each
//! training signal of [`SIGNALS`] (and the curriculum's class probabilities), and the share of
//! evaluation episodes failing by each failure kind, averaged over the epochs from the one
//! where it parts to its last, against the other seeds' (or the reference's) over the same
//! epochs. The score is the gap in units of the others' standard deviation, that deviation
//! floored at [`SCORE_FLOOR`] of the others' magnitude and at [`SCORE_FLOOR_ABS`] (one
//! reference run has none), so that a signal flat across the others still ranks by its
//! relative gap: a critic loss a million times the others' ranks above a Q twice theirs.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use serde::Serialize;

use crate::analysis::compare::{class_rates, RunOutcomes};
use crate::analysis::stats::mean_std;
use crate::trace::Phase;

/// Smallest gap from the other seeds' mean that counts (one in four evaluation episodes).
pub const MIN_GAP: f64 = 0.25;
/// Gap in units of the other seeds' standard deviation.
pub const K: f64 = 2.0;
/// Failure cases listed per departure.
pub const MAX_CASES: usize = 10;
/// The training signals compared, by metric name.
pub const SIGNALS: [&str; 15] = [
    "off_table_share",
    "lifted_share",
    "stacked_share",
    "critic_loss",
    "policy_loss",
    "q_mean",
    "q_max",
    "q_above_bound_share",
    "target_max",
    "entropy",
    "alpha",
    "grad_norm/actor",
    "grad_norm/critic",
    "relabelled_share",
    "discovered_goals",
];
/// The others' standard deviation is floored at this share of their mean's magnitude...
pub const SCORE_FLOOR: f64 = 0.05;
/// ... and at this (shares and rates near 0).
pub const SCORE_FLOOR_ABS: f64 = 1e-3;
/// Signals listed per departure.
pub const MAX_SIGNALS: usize = 8;
/// The smallest score listed: a signal within one (floored) std of the others does not part.
pub const MIN_SCORE: f64 = 1.0;

/// A signal of a departing seed against the others' over the epochs from its departure on.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SignalGap {
    /// A metric name, `curriculum/p/<class>`, or `failures/<kind>` (the share of evaluation
    /// episodes that failed so).
    pub signal: String,
    pub value: f64,
    pub others_mean: f64,
    pub others_std: f64,
    /// |value - mean| / max(std, SCORE_FLOOR x |mean|, SCORE_FLOOR_ABS).
    pub score: f64,
}

/// One class at the epoch a seed parts.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ClassGap {
    pub class: String,
    pub value: f64,
    pub others_mean: f64,
    pub others_std: f64,
}

/// A failed evaluation episode of the departing seed at that epoch, in a class where it parts,
/// and how the other seeds' episodes of that class and epoch ended.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Case {
    pub episode_id: u64,
    pub class: String,
    pub kind: String,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Departure {
    pub agent: String,
    pub seed: u64,
    pub trace: String,
    /// Whether the seed falls below the others (a failed seed) or above them.
    pub below: bool,
    pub epoch: u32,
    pub classes: Vec<ClassGap>,
    /// The departing seed's failed episodes there, by episode id.
    pub cases: Vec<Case>,
    /// Failure kinds of the other seeds' episodes of those classes at that epoch: kind -> count.
    pub others_failures: Vec<(String, usize)>,
    /// A succeeding episode of another seed at that epoch (trace, episode id), for a
    /// side-by-side with the first case: one with the same goal when there is one, else one of
    /// the same class.
    pub contrast: Option<(String, u64)>,
    /// Whether the contrast has the first case's very goal (else only its class).
    pub contrast_same_goal: bool,
    /// Whether its success parts from the others' (against a reference run every seed is
    /// listed; one that does not part has its signals compared over all its epochs).
    pub parted: bool,
    /// The signals that part with it, largest score first.
    pub signals: Vec<SignalGap>,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Diagnosis {
    /// Agents with fewer than 3 seeds, which cannot be diagnosed.
    pub skipped_agents: Vec<(String, usize)>,
    /// The reference runs' traces, when the seeds were compared against them.
    pub reference: Vec<String>,
    pub departures: Vec<Departure>,
}

/// Whether `x` is outside the other values.
fn outside(x: f64, others: &[f64]) -> Option<(f64, f64)> {
    let (m, s) = mean_std(others);
    ((x - m).abs() >= MIN_GAP.max(K * s)).then_some((m, s))
}

pub fn diagnose(runs: &[RunOutcomes]) -> Diagnosis {
    let mut by_agent: BTreeMap<&str, Vec<&RunOutcomes>> = BTreeMap::new();
    for r in runs {
        by_agent.entry(&r.agent).or_default().push(r);
    }
    let mut skipped = Vec::new();
    let mut departures = Vec::new();
    for (agent, mut group) in by_agent {
        group.sort_by_key(|r| r.seed);
        if group.len() < 3 {
            skipped.push((agent.to_string(), group.len()));
            continue;
        }
        for (i, run) in group.iter().enumerate() {
            let others: Vec<&RunOutcomes> = group
                .iter()
                .enumerate()
                .filter(|(j, _)| *j != i)
                .map(|(_, r)| *r)
                .collect();
            departures.extend(departure(run, &others, 2, false));
        }
    }
    Diagnosis {
        skipped_agents: skipped,
        reference: Vec::new(),
        departures,
    }
}

/// Every run of `runs` against the `reference` runs (whatever their agents): each one's
/// departure from them, or, when its success does not part, its signals over all its epochs.
pub fn diagnose_against(runs: &[RunOutcomes], reference: &[RunOutcomes]) -> Diagnosis {
    let others: Vec<&RunOutcomes> = reference.iter().collect();
    let mut ordered: Vec<&RunOutcomes> = runs.iter().collect();
    ordered.sort_by(|a, b| (&a.agent, a.seed).cmp(&(&b.agent, b.seed)));
    Diagnosis {
        skipped_agents: Vec::new(),
        reference: reference.iter().map(|r| r.trace.clone()).collect(),
        departures: ordered
            .into_iter()
            .filter_map(|run| departure(run, &others, 1, true))
            .collect(),
    }
}

/// Where `run` parts from `others` (at least `min_others` with a value in a class and epoch),
/// with its cases, the others' failures and the signals; with `always`, a run that does not
/// part is described too (`parted` false, from its first epoch).
fn departure(
    run: &RunOutcomes,
    others: &[&RunOutcomes],
    min_others: usize,
    always: bool,
) -> Option<Departure> {
    let mine = class_rates(run);
    let theirs: Vec<BTreeMap<(u32, String), f64>> = others.iter().map(|r| class_rates(r)).collect();
    let epochs: Vec<u32> = {
        let mut e: Vec<u32> = mine.keys().map(|(e, _)| *e).collect();
        e.dedup();
        e
    };
    // Per epoch: the classes where this seed is outside.
    let gaps_at = |epoch: u32| -> Vec<ClassGap> {
        mine.iter()
            .filter(|((e, _), _)| *e == epoch)
            .filter_map(|((_, class), &x)| {
                let values: Vec<f64> = theirs
                    .iter()
                    .filter_map(|r| r.get(&(epoch, class.clone())).copied())
                    .collect();
                if values.len() < min_others {
                    return None;
                }
                outside(x, &values).map(|(m, s)| ClassGap {
                    class: class.clone(),
                    value: x,
                    others_mean: m,
                    others_std: s,
                })
            })
            .collect()
    };
    let part = epochs.iter().enumerate().find_map(|(k, &e)| {
        let now = gaps_at(e);
        let next_ok = epochs.get(k + 1).is_none_or(|&n| !gaps_at(n).is_empty());
        (!now.is_empty() && next_ok).then_some((e, now))
    });
    let (epoch, classes, parted) = match part {
        Some((e, c)) => (e, c, true),
        None if always => (
            epochs
                .first()
                .copied()
                .or_else(|| run.metrics.first().map(|m| m.epoch))
                .unwrap_or(0),
            Vec::new(),
            false,
        ),
        None => return None,
    };
    let below = classes.iter().map(|g| g.value - g.others_mean).sum::<f64>() < 0.0;
    let in_gap = |class: &str| classes.iter().any(|g| g.class == class);
    let cases: Vec<Case> = run
        .outcomes
        .iter()
        .filter(|o| {
            o.verdict.epoch == epoch
                && o.verdict.phase == Phase::Eval
                && in_gap(&o.verdict.goal_class)
                && o.failure.is_some()
        })
        .take(MAX_CASES)
        .map(|o| Case {
            episode_id: o.verdict.episode_id,
            class: o.verdict.goal_class.clone(),
            kind: o.failure.map(|f| f.name().to_string()).unwrap_or_default(),
        })
        .collect();
    let mut others_failures: BTreeMap<String, usize> = BTreeMap::new();
    let mut contrast = None;
    let mut contrast_same_goal = false;
    let first_goal = cases.first().and_then(|c| {
        run.outcomes
            .iter()
            .find(|o| o.verdict.episode_id == c.episode_id)
            .map(|o| o.verdict.goal_key)
    });
    for other in others {
        for o in &other.outcomes {
            let v = &o.verdict;
            if v.epoch != epoch || v.phase != Phase::Eval || !in_gap(&v.goal_class) {
                continue;
            }
            if let Some(f) = o.failure {
                *others_failures.entry(f.name().to_string()).or_default() += 1;
            } else if v.verified() && v.success_last_step && !contrast_same_goal {
                let same_class = cases.first().is_none_or(|c| c.class == v.goal_class);
                if first_goal == Some(v.goal_key) {
                    contrast = Some((other.trace.clone(), v.episode_id));
                    contrast_same_goal = true;
                } else if same_class && contrast.is_none() {
                    contrast = Some((other.trace.clone(), v.episode_id));
                }
            }
        }
    }
    let last = run
        .metrics
        .last()
        .map(|m| m.epoch)
        .into_iter()
        .chain(epochs.last().copied())
        .max()
        .unwrap_or(epoch);
    Some(Departure {
        agent: run.agent.clone(),
        seed: run.seed,
        trace: run.trace.clone(),
        below,
        epoch,
        classes,
        cases,
        others_failures: others_failures.into_iter().collect(),
        contrast,
        contrast_same_goal,
        parted,
        signals: signal_gaps(run, others, epoch..=last),
    })
}

/// The run's mean of each signal over `epochs` against the others' means over the same
/// epochs, ranked by score (largest first; ties by name), those of [`MIN_SCORE`] or more, at
/// most [`MAX_SIGNALS`].
pub fn signal_gaps(
    run: &RunOutcomes,
    others: &[&RunOutcomes],
    epochs: std::ops::RangeInclusive<u32>,
) -> Vec<SignalGap> {
    let mut names: Vec<String> = SIGNALS.iter().map(|s| s.to_string()).collect();
    for m in &run.metrics {
        for x in &m.metrics {
            if x.name.starts_with("curriculum/p/") && !names.contains(&x.name) {
                names.push(x.name.clone());
            }
        }
    }
    for kind in crate::analysis::eval::FailureKind::ALL {
        names.push(format!("failures/{}", kind.name()));
    }
    // A signal gone NaN or infinite where the others' stayed finite ranks first, whatever
    // its finite epochs say (they are averaged without those epochs below).
    let mut out: Vec<SignalGap> = names
        .iter()
        .filter(|name| !name.starts_with("failures/"))
        .filter_map(|name| {
            let share = non_finite_share(run, name, &epochs)?;
            let others_clean = others
                .iter()
                .all(|o| non_finite_share(o, name, &epochs).is_none_or(|x| x == 0.0));
            (share > 0.0 && others_clean).then(|| SignalGap {
                signal: format!("{name} (non-finite)"),
                value: share,
                others_mean: 0.0,
                others_std: 0.0,
                score: f64::INFINITY,
            })
        })
        .collect();
    out.extend(names.iter().filter_map(|name| {
        let x = signal_mean(run, name, &epochs)?;
        let values: Vec<f64> = others
            .iter()
            .filter_map(|o| signal_mean(o, name, &epochs))
            .collect();
        if values.is_empty() {
            return None;
        }
        let (m, s) = mean_std(&values);
        let scale = s.max(SCORE_FLOOR * m.abs()).max(SCORE_FLOOR_ABS);
        let score = (x - m).abs() / scale;
        (score.is_finite() && score >= MIN_SCORE).then(|| SignalGap {
            signal: name.clone(),
            value: x,
            others_mean: m,
            others_std: s,
            score,
        })
    }));
    out.sort_by(|a, b| {
        b.score
            .total_cmp(&a.score)
            .then_with(|| a.signal.cmp(&b.signal))
    });
    out.truncate(MAX_SIGNALS);
    out
}

/// The values of metric `name` in the run's epochs within `epochs`, in epoch order.
fn metric_values(
    run: &RunOutcomes,
    name: &str,
    epochs: &std::ops::RangeInclusive<u32>,
) -> Vec<f64> {
    run.metrics
        .iter()
        .filter(|m| epochs.contains(&m.epoch))
        .filter_map(|m| {
            m.metrics
                .iter()
                .find(|x| x.name == name)
                .and_then(|x| x.value)
        })
        .collect()
}

/// The share of the run's epochs in `epochs` recording metric `name` whose value is NaN or
/// infinite (`None` when none records it).
fn non_finite_share(
    run: &RunOutcomes,
    name: &str,
    epochs: &std::ops::RangeInclusive<u32>,
) -> Option<f64> {
    let values = metric_values(run, name, epochs);
    (!values.is_empty())
        .then(|| values.iter().filter(|v| !v.is_finite()).count() as f64 / values.len() as f64)
}

/// A run's mean of signal `name` over the epochs in `epochs` that it has: a metric, or for
/// `failures/<kind>` the share of its evaluation episodes there that failed so.
fn signal_mean(
    run: &RunOutcomes,
    name: &str,
    epochs: &std::ops::RangeInclusive<u32>,
) -> Option<f64> {
    if let Some(kind) = name.strip_prefix("failures/") {
        let evals: Vec<_> = run
            .outcomes
            .iter()
            .filter(|o| o.verdict.phase == Phase::Eval && epochs.contains(&o.verdict.epoch))
            .collect();
        if evals.is_empty() {
            return None;
        }
        let n = evals
            .iter()
            .filter(|o| o.failure.is_some_and(|f| f.name() == kind))
            .count();
        return Some(n as f64 / evals.len() as f64);
    }
    let mut values = metric_values(run, name, epochs);
    values.retain(|v| v.is_finite());
    (!values.is_empty()).then(|| values.iter().sum::<f64>() / values.len() as f64)
}

pub fn render(d: &Diagnosis) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "rule: a seed is outside when |x - mean(others)| >= max({MIN_GAP}, {K} std(others)) in a \
         class at an epoch, and parts at the first epoch where that holds two evaluations running"
    );
    for (agent, n) in &d.skipped_agents {
        let _ = writeln!(
            s,
            "{agent}: {n} seed(s), at least 3 needed (or --reference-run): not diagnosed"
        );
    }
    let against = if d.reference.is_empty() {
        "the others".to_string()
    } else {
        format!("the reference ({})", d.reference.join(", "))
    };
    if d.departures.is_empty() {
        let _ = writeln!(s, "no seed parts from {against}");
    }
    for p in &d.departures {
        if p.parted {
            let _ = writeln!(
                s,
                "{} seed {} ({}) parts {} {against} at epoch {}:",
                p.agent,
                p.seed,
                p.trace,
                if p.below { "below" } else { "above" },
                p.epoch
            );
        } else {
            let _ = writeln!(
                s,
                "{} seed {} ({}) does not part from {against} in success:",
                p.agent, p.seed, p.trace
            );
        }
        for g in &p.classes {
            let _ = writeln!(
                s,
                "  {:8} {:.3} against {:.3} +- {:.3}",
                g.class, g.value, g.others_mean, g.others_std
            );
        }
        for c in &p.cases {
            let _ = writeln!(
                s,
                "  failed episode {} ({}): {}",
                c.episode_id, c.class, c.kind
            );
        }
        if !p.others_failures.is_empty() {
            let kinds: Vec<String> = p
                .others_failures
                .iter()
                .map(|(k, n)| format!("{k} {n}"))
                .collect();
            let _ = writeln!(s, "  the other seeds' failures there: {}", kinds.join(", "));
        }
        if let Some((trace, id)) = &p.contrast {
            let what = if p.contrast_same_goal {
                "the same goal"
            } else {
                "the same class"
            };
            let _ = writeln!(s, "  a success of {what}: {trace} episode {id}");
        }
        if !p.signals.is_empty() {
            let _ = writeln!(
                s,
                "  signals that part with it (epochs {} on; score: gap in the others' std):",
                p.epoch
            );
            for line in signal_lines(p) {
                let _ = writeln!(s, "    {line}");
            }
        }
    }
    s
}

/// A number in at most 11 characters: four decimals, or an exponent when large or small.
fn short(x: f64) -> String {
    if x != 0.0 && !(1e-3..1e5).contains(&x.abs()) {
        format!("{x:.3e}")
    } else {
        format!("{x:.4}")
    }
}

/// The departure's signals, one line each: name, its value against the others', score.
pub fn signal_lines(p: &Departure) -> Vec<String> {
    p.signals
        .iter()
        .map(|g| {
            format!(
                "{:30} {:>11} against {:>11} +- {:<11} score {}",
                g.signal,
                short(g.value),
                short(g.others_mean),
                short(g.others_std),
                short(g.score)
            )
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analysis::eval::{EpisodeOutcome, FailureKind};
    use crate::analysis::replay::EpisodeVerdict;

    fn outcome(id: u64, epoch: u32, class: &str, success: bool, goal_key: u64) -> EpisodeOutcome {
        EpisodeOutcome {
            verdict: EpisodeVerdict {
                episode_id: id,
                phase: Phase::Eval,
                goal_kind: "semantic".into(),
                goal_class: class.into(),
                policy: "sac".into(),
                epoch,
                steps_recorded: 10,
                steps_verified: 10,
                complete: true,
                divergence: None,
                success_last_step: success,
                success_ever: success,
                recorded_success_last_step: Some(success),
                recorded_success_ever: Some(success),
                final_reward: 0.0,
                final_positions: vec![],
                goal_key,
                verified_end: None,
            },
            failure: (!success).then_some(FailureKind::NeverGrasped),
            unmet: None,
            handling: None,
        }
    }

    /// Seed `seed` of 4 epochs x 4 C1 episodes; `rate(epoch)` successes of 4.
    fn run(seed: u64, rate: impl Fn(u32) -> usize) -> RunOutcomes {
        let mut outcomes = Vec::new();
        for epoch in 0..4 {
            for k in 0..4 {
                let id = u64::from(epoch) * 4 + k as u64;
                // Each seed meets the same four goals in a different order.
                let goal = (k as u64 + seed) % 4;
                outcomes.push(outcome(id, epoch, "C1", k < rate(epoch), goal));
            }
        }
        RunOutcomes {
            trace: format!("seed{seed}.mcap"),
            agent: "S-RN".into(),
            seed,
            outcomes,
            complete_epochs: None,
            metrics: Vec::new(),
        }
    }

    #[test]
    fn a_seed_that_collapses_is_found_where_it_parts() {
        let mut runs: Vec<RunOutcomes> = (0..3).map(|s| run(s, |_| 4)).collect();
        // Seed 3 follows the others, wobbles once at epoch 1 (not a departure: it comes back),
        // then collapses at the last epoch.
        runs.push(run(3, |e| match e {
            1 => 2,
            3 => 0,
            _ => 4,
        }));
        let d = diagnose(&runs);
        assert_eq!(d.departures.len(), 1, "{}", render(&d));
        let p = &d.departures[0];
        assert_eq!((p.seed, p.epoch, p.below), (3, 3, true), "{}", render(&d));
        assert_eq!(p.classes[0].class, "C1");
        assert_eq!(p.cases.len(), 4);
        assert_eq!(p.cases[0].kind, "never-grasped");
        // The first case (episode 12, goal 3) is set beside seed 0's success with goal 3
        // (episode 15), not its first success of the class (episode 12, goal 0).
        assert_eq!(p.cases[0].episode_id, 12);
        assert_eq!(p.contrast, Some(("seed0.mcap".to_string(), 15)));
        assert!(p.contrast_same_goal);
    }

    /// `run` with per-epoch metrics: critic loss and off-table share as given, the rest equal.
    fn with_signals(mut r: RunOutcomes, critic: impl Fn(u32) -> f64, off: f64) -> RunOutcomes {
        use crate::trace::{EpochMetrics, Metric};
        let m = |name: &str, v: f64| Metric {
            name: name.into(),
            value: Some(v),
        };
        r.metrics = (0..4)
            .map(|e| EpochMetrics {
                epoch: e,
                class_rates: Vec::new(),
                global_success_rate: None,
                metrics: vec![
                    m("critic_loss", critic(e)),
                    m("off_table_share", off),
                    m("entropy", -4.0),
                    m("curriculum/p/S2", 0.2),
                ],
            })
            .collect();
        r
    }

    #[test]
    fn the_signals_that_part_with_a_seed_are_ranked() {
        let mut runs: Vec<RunOutcomes> = (0..3)
            .map(|s| with_signals(run(s, |_| 4), |_| 0.5 + 0.01 * s as f64, 0.1))
            .collect();
        // Seed 3 collapses at epoch 3; its critic loss runs away there, and it sweeps blocks
        // off the table a little more; its entropy matches the others'.
        runs.push(with_signals(
            run(3, |e| if e >= 3 { 0 } else { 4 }),
            |e| if e >= 3 { 20.0 } else { 0.5 },
            0.15,
        ));
        let d = diagnose(&runs);
        assert_eq!(d.departures.len(), 1, "{}", render(&d));
        let p = &d.departures[0];
        assert!(p.parted);
        let names: Vec<&str> = p.signals.iter().map(|g| g.signal.as_str()).collect();
        // Its evaluations all fail by never grasping, the others' none; its critic loss is 40
        // times theirs.
        assert_eq!(
            names[..2],
            ["failures/never-grasped", "critic_loss"],
            "{}",
            render(&d)
        );
        assert!(names.contains(&"off_table_share"), "{names:?}");
        assert!(!names.contains(&"entropy") && !names.contains(&"curriculum/p/S2"));
        assert!(p.signals.windows(2).all(|w| w[0].score >= w[1].score));
        let g = &p.signals[1];
        assert_eq!((g.value, g.others_mean), (20.0, 0.51));
        assert!(render(&d).contains("signals that part with it (epochs 3 on"));
    }

    #[test]
    fn a_signal_gone_non_finite_ranks_first() {
        let reference = vec![with_signals(run(0, |_| 4), |_| 0.5, 0.1)];
        // Critic loss NaN from epoch 2 (every epoch of the window), off-table share far off.
        let failing = with_signals(
            run(7, |e| if e >= 1 { 0 } else { 4 }),
            |e| if e >= 2 { f64::NAN } else { 0.5 },
            0.9,
        );
        let d = diagnose_against(&[failing], &reference);
        let p = &d.departures[0];
        assert_eq!(
            p.signals[0].signal,
            "critic_loss (non-finite)",
            "{}",
            render(&d)
        );
        assert_eq!(p.signals[0].value, 2.0 / 3.0, "epochs 2 and 3 of 1..=3");
        assert!(render(&d).contains("score inf"));
    }

    #[test]
    fn one_seed_is_compared_against_a_reference_run() {
        let reference = vec![with_signals(run(0, |_| 4), |_| 0.5, 0.1)];
        let failing = with_signals(run(7, |e| if e >= 1 { 0 } else { 4 }), |_| 0.5, 0.9);
        // Alone it cannot be diagnosed.
        assert!(diagnose(std::slice::from_ref(&failing))
            .departures
            .is_empty());
        let d = diagnose_against(std::slice::from_ref(&failing), &reference);
        assert_eq!(d.reference, vec!["seed0.mcap".to_string()]);
        let p = &d.departures[0];
        assert_eq!((p.seed, p.epoch, p.below, p.parted), (7, 1, true, true));
        assert_eq!(p.contrast, Some(("seed0.mcap".to_string(), 7)));
        let top: Vec<&str> = p
            .signals
            .iter()
            .take(2)
            .map(|g| g.signal.as_str())
            .collect();
        assert!(top.contains(&"off_table_share"), "{}", render(&d));
        // A seed that matches the reference is still listed, not parted, with no signals.
        let same = with_signals(run(8, |_| 4), |_| 0.5, 0.1);
        let d = diagnose_against(&[same], &reference);
        assert_eq!(d.departures.len(), 1);
        assert!(!d.departures[0].parted && d.departures[0].signals.is_empty());
        assert!(render(&d).contains("does not part from the reference (seed0.mcap)"));
    }

    #[test]
    fn agreeing_seeds_and_small_groups_are_not_flagged() {
        let runs: Vec<RunOutcomes> = (0..3).map(|s| run(s, |e| e as usize)).collect();
        assert!(diagnose(&runs).departures.is_empty());
        let d = diagnose(&runs[..2]);
        assert_eq!(d.skipped_agents, vec![("S-RN".to_string(), 2)]);
    }
}
