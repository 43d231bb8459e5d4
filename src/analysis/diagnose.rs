//! Diagnosing failed seeds: among the runs of one agent, the seeds whose success curves fall
//! outside the others', where they part, and the first failure cases that differ.
//!
//! The rule, per agent, class and evaluation epoch, for a seed with value `x` (last-step success
//! rate of the class, from the re-simulated episodes) against the other seeds' values (mean `m`,
//! sample std `s`): the seed is *outside* when `|x - m| >= max(MIN_GAP, K * s)`. A seed *parts*
//! at the first epoch from which it is outside in at least one class at that epoch and at the
//! next evaluated epoch too (or at the last epoch), so a single noisy evaluation does not count.
//! Agents need at least 3 seeds.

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
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Diagnosis {
    /// Agents with fewer than 3 seeds, which cannot be diagnosed.
    pub skipped_agents: Vec<(String, usize)>,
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
        let all: Vec<BTreeMap<(u32, String), f64>> = group.iter().map(|r| class_rates(r)).collect();
        let epochs: Vec<u32> = {
            let mut e: Vec<u32> = all[0].keys().map(|(e, _)| *e).collect();
            e.dedup();
            e
        };
        for (i, run) in group.iter().enumerate() {
            // Per epoch: the classes where this seed is outside.
            let gaps_at = |epoch: u32| -> Vec<ClassGap> {
                all[i]
                    .iter()
                    .filter(|((e, _), _)| *e == epoch)
                    .filter_map(|((_, class), &x)| {
                        let others: Vec<f64> = all
                            .iter()
                            .enumerate()
                            .filter(|(j, _)| *j != i)
                            .filter_map(|(_, r)| r.get(&(epoch, class.clone())).copied())
                            .collect();
                        if others.len() < 2 {
                            return None;
                        }
                        outside(x, &others).map(|(m, s)| ClassGap {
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
            let Some((epoch, classes)) = part else {
                continue;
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
            for (j, other) in group.iter().enumerate() {
                if j == i {
                    continue;
                }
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
            departures.push(Departure {
                agent: agent.to_string(),
                seed: run.seed,
                trace: run.trace.clone(),
                below,
                epoch,
                classes,
                cases,
                others_failures: others_failures.into_iter().collect(),
                contrast,
                contrast_same_goal,
            });
        }
    }
    Diagnosis {
        skipped_agents: skipped,
        departures,
    }
}

pub fn render(d: &Diagnosis) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "rule: a seed is outside when |x - mean(others)| >= max({MIN_GAP}, {K} std(others)) in a \
         class at an epoch, and parts at the first epoch where that holds two evaluations running"
    );
    for (agent, n) in &d.skipped_agents {
        let _ = writeln!(s, "{agent}: {n} seed(s), at least 3 needed: not diagnosed");
    }
    if d.departures.is_empty() {
        let _ = writeln!(s, "no seed parts from the others");
    }
    for p in &d.departures {
        let _ = writeln!(
            s,
            "{} seed {} ({}) parts {} the others at epoch {}:",
            p.agent,
            p.seed,
            p.trace,
            if p.below { "below" } else { "above" },
            p.epoch
        );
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
    }
    s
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
            },
            failure: (!success).then_some(FailureKind::NeverGrasped),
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

    #[test]
    fn agreeing_seeds_and_small_groups_are_not_flagged() {
        let runs: Vec<RunOutcomes> = (0..3).map(|s| run(s, |e| e as usize)).collect();
        assert!(diagnose(&runs).departures.is_empty());
        let d = diagnose(&runs[..2]);
        assert_eq!(d.skipped_agents, vec![("S-RN".to_string(), 2)]);
    }
}
