//! Health checks on a training run's per-epoch metrics: rules written here, printed in every
//! report of a training trace, each naming the epoch where it first fires.
//!
//! 1. **non-finite**: a metric or success rate of the epoch is NaN or infinite.
//! 2. **q-above-bound**: the largest Q value on an epoch's update batches exceeds the largest
//!    possible soft return by [`Q_BOUND_MARGIN`]: (n_blocks + gamma alpha 4 ln 2) / (1 - gamma),
//!    a step's reward being at most the number of blocks and SAC's entropy bonus at most
//!    alpha times the entropy of a uniform action on [-1, 1]^4 (4 ln 2). The critic has left
//!    the values any policy can earn. (The trace's `q_above_bound_share` counts the Q values
//!    above n_blocks / (1 - gamma), without the bonus.)
//! 3. **critic-loss-growing**: the critic loss grew at each of [`CRITIC_GROWTH_EPOCHS`] epochs
//!    running, to at least [`CRITIC_GROWTH_FACTOR`] times its value before them.
//! 4. **entropy-collapsed**: the policy's entropy on the update batches fell below
//!    [`ENTROPY_FLOOR_PER_DIM`] nats per action dimension (a Gaussian's standard deviation
//!    under about 0.012, 0.6% of the [-1, 1] range, in every dimension): exploration has
//!    stopped.
//! 5. **stuck-at-random**: at an evaluation after [`STUCK_AFTER_EPOCHS`] epochs, the global
//!    success rate is within [`STUCK_MARGIN`] of the random policy's on the run's world and
//!    classes ([`crate::analysis::baseline`], computed by the report from episodes it
//!    simulates).
//! 6. **blocks-swept**: in an epoch, most training episodes ([`SWEPT_SHARE`] or more) end with a
//!    block off the table.
//! 7. **stacks-unseen**: after [`STUCK_AFTER_EPOCHS`] epochs, fewer than [`STACKS_SEEN_SHARE`]
//!    of the training episodes so far ever had a block directly on another: all of them as
//!    the training counted them (the `stacked_share` metric, by
//!    [`crate::sim::goals::lifted_stacked`] of each step), or, in a trace recorded before that
//!    metric, the recorded ones as the report counts them from their re-simulated states
//!    ([`crate::analysis::eval::BlockHandling`]).
//!    Hindsight relabelling makes goals only of what the episodes achieved: with no stack in
//!    them, no stack goal is ever relabelled, and the stack classes can only be learned from
//!    the rare stack the policy stumbles on.
//!
//! Pure functions of the metrics records and a [`HealthContext`]; a rule whose metric a trace
//! lacks (older traces record only the losses and alpha) is reported as not checked.

use crate::trace::EpochMetrics;

/// How far above the largest possible soft return the largest Q must be to fire (estimates
/// of a return at the bound scatter around it).
pub const Q_BOUND_MARGIN: f64 = 1.1;
/// Epochs of growth in a row that make the critic loss "growing".
pub const CRITIC_GROWTH_EPOCHS: usize = 5;
/// How much the critic loss must have grown over those epochs.
pub const CRITIC_GROWTH_FACTOR: f64 = 2.0;
/// The entropy floor, per action dimension (nats).
pub const ENTROPY_FLOOR_PER_DIM: f64 = -3.0;
/// Epochs before a run may be called stuck.
pub const STUCK_AFTER_EPOCHS: u32 = 10;
/// How close to the random policy's global success counts as stuck.
pub const STUCK_MARGIN: f64 = 0.05;
/// The share of training episodes ending off the table that counts as "most".
pub const SWEPT_SHARE: f64 = 0.5;
/// The share of training episodes with a stack at some step below which stacks count as
/// unseen.
pub const STACKS_SEEN_SHARE: f64 = 0.01;

/// The action's dimensions (dx, dy, dz, fingers).
const ACTION_DIMS: f64 = 4.0;

/// The health rules, in the order they are printed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum HealthRule {
    NonFinite,
    QAboveBound,
    CriticLossGrowing,
    EntropyCollapsed,
    StuckAtRandom,
    BlocksSwept,
    StacksUnseen,
}

crate::named_enum!(HealthRule, "health rule", {
    NonFinite => "non-finite",
    QAboveBound => "q-above-bound",
    CriticLossGrowing => "critic-loss-growing",
    EntropyCollapsed => "entropy-collapsed",
    StuckAtRandom => "stuck-at-random",
    BlocksSwept => "blocks-swept",
    StacksUnseen => "stacks-unseen",
});

impl HealthRule {
    pub const ALL: [HealthRule; 7] = [
        HealthRule::NonFinite,
        HealthRule::QAboveBound,
        HealthRule::CriticLossGrowing,
        HealthRule::EntropyCollapsed,
        HealthRule::StuckAtRandom,
        HealthRule::BlocksSwept,
        HealthRule::StacksUnseen,
    ];

    /// The rule in one line, with the run's numbers.
    pub fn rule(&self, ctx: &HealthContext) -> String {
        match self {
            HealthRule::NonFinite => "a metric or success rate is NaN or infinite".into(),
            HealthRule::QAboveBound => format!(
                "the largest Q on the update batches exceeds {Q_BOUND_MARGIN}x the largest \
                 possible soft return, (n_blocks + gamma alpha 4 ln 2) / (1 - gamma) \
                 (= {:.1} at alpha {:.2})",
                ctx.largest_soft_return(ctx.alpha),
                ctx.alpha
            ),
            HealthRule::CriticLossGrowing => format!(
                "the critic loss grew at each of {CRITIC_GROWTH_EPOCHS} epochs running, to \
                 {CRITIC_GROWTH_FACTOR}x or more"
            ),
            HealthRule::EntropyCollapsed => format!(
                "the policy's entropy is below {:.0} nats ({ENTROPY_FLOOR_PER_DIM} per action \
                 dimension)",
                ENTROPY_FLOOR_PER_DIM * ACTION_DIMS
            ),
            HealthRule::StuckAtRandom => match ctx.random_global_success {
                Some(r) => format!(
                    "after {STUCK_AFTER_EPOCHS} epochs the global success is within \
                     {STUCK_MARGIN} of a random policy's ({r:.3})"
                ),
                None => format!(
                    "after {STUCK_AFTER_EPOCHS} epochs the global success is within \
                     {STUCK_MARGIN} of a random policy's"
                ),
            },
            HealthRule::BlocksSwept => format!(
                "{:.0}% or more of an epoch's training episodes end with a block off the table",
                SWEPT_SHARE * 100.0
            ),
            HealthRule::StacksUnseen => format!(
                "after {STUCK_AFTER_EPOCHS} epochs, fewer than {:.0}% of the {}training \
                 episodes so far had a block on another at any step",
                STACKS_SEEN_SHARE * 100.0,
                ctx.training_episodes_counted.adjective()
            ),
        }
    }

    /// The metric a rule reads (`None`: the success rates, or every value).
    fn needs(&self) -> Option<&'static str> {
        match self {
            HealthRule::NonFinite | HealthRule::StuckAtRandom | HealthRule::StacksUnseen => None,
            HealthRule::QAboveBound => Some("q_max"),
            HealthRule::CriticLossGrowing => Some("critic_loss"),
            HealthRule::EntropyCollapsed => Some("entropy"),
            HealthRule::BlocksSwept => Some("off_table_share"),
        }
    }
}

/// What the rules need to know of the run.
#[derive(Clone, Debug, PartialEq)]
pub struct HealthContext {
    pub n_blocks: usize,
    pub gamma: f64,
    /// The configured entropy weight (the initial one when it is tuned; each epoch's recorded
    /// `alpha` is used where there is one).
    pub alpha: f64,
    /// The random policy's global success on the run's world and classes, when computed.
    pub random_global_success: Option<f64>,
    /// What the training episodes did with the blocks, per epoch in epoch order (`None`: not
    /// counted)...
    pub training_handling: Option<Vec<EpochHandling>>,
    /// ... and which of them it counts.
    pub training_episodes_counted: EpisodesCounted,
}

/// Which training episodes [`HealthContext::training_handling`] counts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EpisodesCounted {
    /// Every one, as the training counted them (the `lifted_share` and `stacked_share` metrics).
    Every,
    /// The recorded ones that verified, from their re-simulated states (a trace recorded before
    /// those metrics).
    Recorded,
}

impl EpisodesCounted {
    /// "recorded " or nothing, before "training episodes".
    fn adjective(self) -> &'static str {
        match self {
            EpisodesCounted::Every => "",
            EpisodesCounted::Recorded => "recorded ",
        }
    }
}

/// What one epoch's training episodes (every one, or the recorded ones that verified) did with
/// the blocks.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct EpochHandling {
    pub epoch: u32,
    pub episodes: u64,
    /// Episodes with a block lifted at some step.
    pub lifted_episodes: u64,
    /// Episodes with a block on another at some step.
    pub stacked_episodes: u64,
}

impl HealthContext {
    /// The largest possible discounted return: n_blocks per step, forever.
    pub fn largest_return(&self) -> f64 {
        self.n_blocks as f64 / (1.0 - self.gamma)
    }

    /// The largest possible soft return of SAC's critic at entropy weight `alpha`: each step's
    /// reward at most n_blocks, plus gamma alpha times the next action's entropy, at most
    /// 4 ln 2 (uniform on [-1, 1]^4).
    pub fn largest_soft_return(&self, alpha: f64) -> f64 {
        let bonus = self.gamma * alpha.max(0.0) * 4.0 * std::f64::consts::LN_2;
        (self.n_blocks as f64 + bonus) / (1.0 - self.gamma)
    }
}

/// One rule's verdict on a run.
#[derive(Clone, Debug, PartialEq)]
pub enum HealthVerdict {
    /// Fired first at `epoch`, with what it saw.
    Fired { epoch: u32, detail: String },
    /// Held at every epoch.
    Passed,
    /// The trace lacks what the rule reads (named).
    NotChecked { reason: String },
}

/// One rule and its verdict.
#[derive(Clone, Debug, PartialEq)]
pub struct HealthFinding {
    pub rule: HealthRule,
    pub verdict: HealthVerdict,
}

/// A metric of an epoch by name.
pub fn metric(m: &EpochMetrics, name: &str) -> Option<f64> {
    m.metrics
        .iter()
        .find(|x| x.name == name)
        .and_then(|x| x.value)
}

/// Every rule's verdict on `metrics` (in epoch order), in [`HealthRule::ALL`]'s order.
pub fn check(metrics: &[EpochMetrics], ctx: &HealthContext) -> Vec<HealthFinding> {
    HealthRule::ALL
        .iter()
        .map(|&rule| HealthFinding {
            rule,
            verdict: verdict(rule, metrics, ctx),
        })
        .collect()
}

fn verdict(rule: HealthRule, metrics: &[EpochMetrics], ctx: &HealthContext) -> HealthVerdict {
    if metrics.is_empty() {
        return HealthVerdict::NotChecked {
            reason: "no epoch metrics in the trace".into(),
        };
    }
    if let Some(name) = rule.needs() {
        if metrics.iter().all(|m| metric(m, name).is_none()) {
            return HealthVerdict::NotChecked {
                reason: format!("the trace records no {name}"),
            };
        }
    }
    let fired = |epoch: u32, detail: String| HealthVerdict::Fired { epoch, detail };
    match rule {
        HealthRule::NonFinite => {
            for m in metrics {
                let values =
                    m.metrics
                        .iter()
                        .filter_map(|x| x.value.map(|v| (x.name.clone(), v)))
                        .chain(m.class_rates.iter().filter(|c| c.n > 0).filter_map(|c| {
                            c.success_rate.map(|v| (c.class_name.clone(), v.into()))
                        }))
                        .chain(
                            m.global_success_rate
                                .map(|v| ("global".to_string(), v.into())),
                        );
                let bad: Vec<String> = values
                    .filter(|(_, v)| !v.is_finite())
                    .map(|(n, v)| format!("{n} = {v}"))
                    .collect();
                if !bad.is_empty() {
                    return fired(m.epoch, bad.join(", "));
                }
            }
            HealthVerdict::Passed
        }
        HealthRule::QAboveBound => {
            for m in metrics {
                let alpha = metric(m, "alpha").unwrap_or(ctx.alpha);
                let bound = ctx.largest_soft_return(alpha);
                if let Some(q) = metric(m, "q_max").filter(|q| *q > Q_BOUND_MARGIN * bound) {
                    let share = metric(m, "q_above_bound_share").unwrap_or(f64::NAN);
                    // Whether it lasts: a transient overshoot early in training settles.
                    let last = metrics
                        .iter()
                        .rev()
                        .find_map(|m| metric(m, "q_max").map(|q| (m.epoch, q)));
                    let last = match last {
                        Some((e, q)) if e != m.epoch => {
                            format!("; q_max {q:.1} at the last epoch ({e})")
                        }
                        _ => String::new(),
                    };
                    return fired(
                        m.epoch,
                        format!(
                            "q_max {q:.1} > {Q_BOUND_MARGIN} x {bound:.1}; {:.1}% of Q values \
                             above n_blocks / (1 - gamma) = {:.1}{last}",
                            share * 100.0,
                            ctx.largest_return()
                        ),
                    );
                }
            }
            HealthVerdict::Passed
        }
        HealthRule::CriticLossGrowing => {
            let losses: Vec<(u32, f64)> = metrics
                .iter()
                .filter_map(|m| metric(m, "critic_loss").map(|v| (m.epoch, v)))
                .collect();
            let k = CRITIC_GROWTH_EPOCHS;
            for end in k..losses.len() {
                let window = &losses[end - k..=end];
                let grew = window.windows(2).all(|w| w[1].1 > w[0].1);
                let (first, last) = (window[0].1, window[k].1);
                if grew && last >= CRITIC_GROWTH_FACTOR * first {
                    return fired(
                        losses[end].0,
                        format!(
                            "critic loss {first:.4} at epoch {} to {last:.4} at epoch {}",
                            window[0].0, losses[end].0
                        ),
                    );
                }
            }
            HealthVerdict::Passed
        }
        HealthRule::EntropyCollapsed => {
            let floor = ENTROPY_FLOOR_PER_DIM * ACTION_DIMS;
            for m in metrics {
                if let Some(h) = metric(m, "entropy").filter(|h| *h < floor) {
                    let alpha = metric(m, "alpha").unwrap_or(f64::NAN);
                    return fired(
                        m.epoch,
                        format!("entropy {h:.2} nats < {floor:.0}; alpha {alpha:.2e}"),
                    );
                }
            }
            HealthVerdict::Passed
        }
        HealthRule::StuckAtRandom => {
            let Some(random) = ctx.random_global_success else {
                return HealthVerdict::NotChecked {
                    reason: "no random-policy baseline".into(),
                };
            };
            let evaluated: Vec<(u32, f64)> = metrics
                .iter()
                .filter_map(|m| m.global_success_rate.map(|g| (m.epoch, f64::from(g))))
                .collect();
            if evaluated
                .last()
                .is_none_or(|(e, _)| e.saturating_add(1) < STUCK_AFTER_EPOCHS)
            {
                return HealthVerdict::NotChecked {
                    reason: format!("fewer than {STUCK_AFTER_EPOCHS} epochs evaluated"),
                };
            }
            for &(epoch, g) in &evaluated {
                if epoch.saturating_add(1) >= STUCK_AFTER_EPOCHS && g <= random + STUCK_MARGIN {
                    let last = evaluated.last().expect("not empty");
                    return fired(
                        epoch,
                        format!(
                            "global success {g:.3} against the random policy's {random:.3}; \
                             {:.3} at the last evaluation (epoch {})",
                            last.1, last.0
                        ),
                    );
                }
            }
            HealthVerdict::Passed
        }
        HealthRule::BlocksSwept => {
            for m in metrics {
                if let Some(s) = metric(m, "off_table_share").filter(|s| *s >= SWEPT_SHARE) {
                    return fired(
                        m.epoch,
                        format!(
                            "{:.0}% of training episodes ended with a block off the table",
                            s * 100.0
                        ),
                    );
                }
            }
            HealthVerdict::Passed
        }
        HealthRule::StacksUnseen => stacks_unseen(metrics, ctx),
    }
}

/// The stacks-unseen rule: the first epoch from [`STUCK_AFTER_EPOCHS`] on at which the training
/// episodes so far hold too few stacks, with the whole run's counts.
fn stacks_unseen(metrics: &[EpochMetrics], ctx: &HealthContext) -> HealthVerdict {
    if ctx.n_blocks < 2 {
        return HealthVerdict::NotChecked {
            reason: "one block: nothing to stack".into(),
        };
    }
    let Some(handling) = ctx.training_handling.as_ref() else {
        return HealthVerdict::NotChecked {
            reason: "the training episodes were not counted".into(),
        };
    };
    let last_epoch = metrics.iter().map(|m| m.epoch).max().unwrap_or(0);
    let total = handling.iter().fold(EpochHandling::default(), |mut t, h| {
        t.episodes += h.episodes;
        t.lifted_episodes += h.lifted_episodes;
        t.stacked_episodes += h.stacked_episodes;
        t
    });
    if total.episodes == 0 {
        return HealthVerdict::NotChecked {
            reason: match ctx.training_episodes_counted {
                EpisodesCounted::Every => "the run has no training episode".into(),
                EpisodesCounted::Recorded => {
                    "the trace records no training episode that verified".into()
                }
            },
        };
    }
    if last_epoch.saturating_add(1) < STUCK_AFTER_EPOCHS {
        return HealthVerdict::NotChecked {
            reason: format!("fewer than {STUCK_AFTER_EPOCHS} epochs"),
        };
    }
    let share = |n: u64, of: u64| n as f64 / of as f64;
    let (mut episodes, mut stacked, mut checked) = (0u64, 0u64, false);
    for h in handling {
        episodes += h.episodes;
        stacked += h.stacked_episodes;
        if h.epoch.saturating_add(1) < STUCK_AFTER_EPOCHS || episodes == 0 {
            continue;
        }
        checked = true;
        if share(stacked, episodes) < STACKS_SEEN_SHARE {
            return HealthVerdict::Fired {
                epoch: h.epoch,
                detail: format!(
                    "{stacked} of {episodes} {}training episodes to epoch {} had a block on \
                     another; over the run {} of {} ({:.2}%), and {} ({:.1}%) lifted a block",
                    ctx.training_episodes_counted.adjective(),
                    h.epoch,
                    total.stacked_episodes,
                    total.episodes,
                    100.0 * share(total.stacked_episodes, total.episodes),
                    total.lifted_episodes,
                    100.0 * share(total.lifted_episodes, total.episodes),
                ),
            };
        }
    }
    if checked {
        HealthVerdict::Passed
    } else {
        HealthVerdict::NotChecked {
            reason: format!(
                "no {}training episode from epoch {} on",
                ctx.training_episodes_counted.adjective(),
                STUCK_AFTER_EPOCHS - 1
            ),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trace::{ClassRate, Metric};

    fn ctx() -> HealthContext {
        HealthContext {
            n_blocks: 3,
            gamma: 0.98,
            alpha: 0.2,
            random_global_success: Some(0.02),
            training_handling: Some(handling(20, 2)),
            training_episodes_counted: EpisodesCounted::Recorded,
        }
    }

    /// `n` epochs of 10 recorded training episodes, 5 lifting a block and `stacked` stacking.
    fn handling(n: u32, stacked: u64) -> Vec<EpochHandling> {
        (0..n)
            .map(|epoch| EpochHandling {
                epoch,
                episodes: 10,
                lifted_episodes: 5,
                stacked_episodes: stacked,
            })
            .collect()
    }

    fn stacks_verdict(ctx: &HealthContext) -> HealthVerdict {
        check(&run(20), ctx)
            .into_iter()
            .find(|f| f.rule == HealthRule::StacksUnseen)
            .unwrap()
            .verdict
    }

    /// A healthy epoch: losses flat, Q well below 150, entropy -4, few blocks off the table,
    /// success rising with the epoch.
    fn epoch(e: u32) -> EpochMetrics {
        let m = |name: &str, v: f64| Metric {
            name: name.into(),
            value: Some(v),
        };
        EpochMetrics {
            epoch: e,
            class_rates: vec![ClassRate {
                class_name: "C1".into(),
                success_rate: Some(0.1 + 0.02 * e as f32),
                n: 10,
            }],
            global_success_rate: Some(0.1 + 0.02 * e as f32),
            metrics: vec![
                m("critic_loss", 0.5),
                m("alpha", 0.05),
                m("entropy", -4.0),
                m("q_max", 40.0),
                m("q_above_bound_share", 0.0),
                m("off_table_share", 0.1),
            ],
        }
    }

    fn run(n: u32) -> Vec<EpochMetrics> {
        (0..n).map(epoch).collect()
    }

    fn set(m: &mut EpochMetrics, name: &str, v: f64) {
        m.metrics.iter_mut().find(|x| x.name == name).unwrap().value = Some(v);
    }

    fn fired_at(metrics: &[EpochMetrics], rule: HealthRule) -> Option<u32> {
        let f = check(metrics, &ctx());
        match &f.iter().find(|x| x.rule == rule).unwrap().verdict {
            HealthVerdict::Fired { epoch, .. } => Some(*epoch),
            _ => None,
        }
    }

    #[test]
    fn a_healthy_run_passes_every_rule() {
        for f in check(&run(20), &ctx()) {
            assert_eq!(f.verdict, HealthVerdict::Passed, "{}", f.rule);
        }
    }

    #[test]
    fn a_nan_anywhere_fires_non_finite_at_its_epoch() {
        let mut r = run(20);
        set(&mut r[7], "alpha", f64::NAN);
        assert_eq!(fired_at(&r, HealthRule::NonFinite), Some(7));
        let mut r = run(20);
        r[4].class_rates[0].success_rate = Some(f32::INFINITY);
        assert_eq!(fired_at(&r, HealthRule::NonFinite), Some(4));
        // A class with no episodes has a NaN rate by definition.
        let mut r = run(20);
        r[4].class_rates[0] = ClassRate {
            class_name: "S5".into(),
            success_rate: Some(f32::NAN),
            n: 0,
        };
        assert_eq!(fired_at(&r, HealthRule::NonFinite), None);
    }

    #[test]
    fn q_past_the_largest_return_fires_q_above_bound() {
        // The soft bound at alpha 0.05 (the epochs' recorded alpha):
        // (3 + 0.98 x 0.05 x 4 ln 2) / 0.02 = 156.8; it fires above 1.1 x that, 172.5.
        let bound = ctx().largest_soft_return(0.05);
        assert!((bound - 156.79).abs() < 0.01, "{bound}");
        let mut r = run(20);
        // A successful run's Q sits at the bound, and scatters past it: not a divergence.
        set(&mut r[11], "q_max", 160.0);
        assert_eq!(fired_at(&r, HealthRule::QAboveBound), None);
        set(&mut r[12], "q_max", 173.0);
        set(&mut r[15], "q_max", 900.0);
        assert_eq!(fired_at(&r, HealthRule::QAboveBound), Some(12));
        // Without a recorded alpha, the configured one (0.2): 1.1 x 177.2.
        for m in &mut r {
            m.metrics.retain(|x| x.name != "alpha");
        }
        assert_eq!(fired_at(&r, HealthRule::QAboveBound), Some(15));
    }

    #[test]
    fn a_critic_loss_growing_five_epochs_running_fires() {
        let mut r = run(20);
        // Growth over four epochs, or five that stay under 2x, does not fire.
        for (i, e) in (3..8).enumerate() {
            set(&mut r[e], "critic_loss", 0.5 + 0.1 * i as f64);
        }
        assert_eq!(fired_at(&r, HealthRule::CriticLossGrowing), None);
        for (i, e) in (10..16).enumerate() {
            set(&mut r[e], "critic_loss", 0.5 * 1.2f64.powi(i as i32));
        }
        assert_eq!(fired_at(&r, HealthRule::CriticLossGrowing), Some(15));
    }

    #[test]
    fn an_entropy_below_the_floor_fires_entropy_collapsed() {
        let mut r = run(20);
        set(&mut r[9], "entropy", -11.9);
        assert_eq!(fired_at(&r, HealthRule::EntropyCollapsed), None);
        set(&mut r[13], "entropy", -12.5);
        assert_eq!(fired_at(&r, HealthRule::EntropyCollapsed), Some(13));
    }

    #[test]
    fn success_at_the_random_level_after_ten_epochs_fires_stuck() {
        let mut r = run(20);
        for m in &mut r {
            m.global_success_rate = Some(0.05);
        }
        // Within 0.05 of 0.02 from the start, but only called stuck at the tenth epoch.
        assert_eq!(fired_at(&r, HealthRule::StuckAtRandom), Some(9));
        // Too short a run, or no baseline: not checked.
        let short = &r[..8];
        let f = check(short, &ctx());
        assert!(matches!(f[4].verdict, HealthVerdict::NotChecked { .. }));
        let no_baseline = HealthContext {
            random_global_success: None,
            ..ctx()
        };
        assert!(matches!(
            check(&r, &no_baseline)[4].verdict,
            HealthVerdict::NotChecked { .. }
        ));
    }

    #[test]
    fn most_episodes_off_the_table_fires_blocks_swept() {
        let mut r = run(20);
        set(&mut r[2], "off_table_share", 0.49);
        assert_eq!(fired_at(&r, HealthRule::BlocksSwept), None);
        set(&mut r[6], "off_table_share", 0.5);
        assert_eq!(fired_at(&r, HealthRule::BlocksSwept), Some(6));
    }

    #[test]
    fn training_episodes_without_stacks_fire_stacks_unseen_from_epoch_ten() {
        let mut h = handling(20, 0);
        // One stack in 100 episodes by epoch 9 is not below 1%; none after it brings the share
        // below at epoch 10 (1 of 110).
        h[0].stacked_episodes = 1;
        let c = HealthContext {
            training_handling: Some(h.clone()),
            ..ctx()
        };
        match stacks_verdict(&c) {
            HealthVerdict::Fired { epoch, detail } => {
                assert_eq!(epoch, 10);
                assert!(
                    detail.starts_with("1 of 110 recorded training episodes to epoch 10"),
                    "{detail}"
                );
                assert!(
                    detail.contains("over the run 1 of 200 (0.50%), and 100 (50.0%) lifted"),
                    "{detail}"
                );
            }
            v => panic!("{v:?}"),
        }
        // Stacks in 2 of every 10 episodes: passes.
        assert_eq!(stacks_verdict(&ctx()), HealthVerdict::Passed);
        // Counted by the training, of every episode: said so.
        let every = HealthContext {
            training_episodes_counted: EpisodesCounted::Every,
            ..c
        };
        match stacks_verdict(&every) {
            HealthVerdict::Fired { epoch: 10, detail } => {
                assert!(
                    detail.starts_with("1 of 110 training episodes to epoch 10"),
                    "{detail}"
                )
            }
            v => panic!("{v:?}"),
        }
        assert!(!HealthRule::StacksUnseen.rule(&every).contains("recorded"));
        assert!(HealthRule::StacksUnseen
            .rule(&ctx())
            .contains("recorded training"));
    }

    #[test]
    fn stacks_unseen_is_not_checked_without_what_it_reads() {
        let not_checked = |c: HealthContext| {
            assert!(
                matches!(stacks_verdict(&c), HealthVerdict::NotChecked { .. }),
                "{:?}",
                stacks_verdict(&c)
            )
        };
        not_checked(HealthContext {
            training_handling: None,
            ..ctx()
        });
        not_checked(HealthContext {
            n_blocks: 1,
            training_handling: Some(handling(20, 0)),
            ..ctx()
        });
        // Recorded training episodes only before epoch 9 (or none at all).
        not_checked(HealthContext {
            training_handling: Some(handling(5, 0)),
            ..ctx()
        });
        not_checked(HealthContext {
            training_handling: Some(Vec::new()),
            ..ctx()
        });
    }

    #[test]
    fn an_old_trace_without_the_signals_is_not_checked_for_them() {
        let mut r = run(20);
        for m in &mut r {
            m.metrics
                .retain(|x| x.name == "critic_loss" || x.name == "alpha");
        }
        let f = check(&r, &ctx());
        for rule in [
            HealthRule::QAboveBound,
            HealthRule::EntropyCollapsed,
            HealthRule::BlocksSwept,
        ] {
            let v = &f.iter().find(|x| x.rule == rule).unwrap().verdict;
            assert!(
                matches!(v, HealthVerdict::NotChecked { .. }),
                "{rule}: {v:?}"
            );
        }
        assert!(check(&[], &ctx())
            .iter()
            .all(|f| matches!(f.verdict, HealthVerdict::NotChecked { .. })));
    }

    #[test]
    fn an_epoch_at_the_end_of_the_counter_does_not_overflow() {
        let mut r = run(20);
        r[19].epoch = u32::MAX;
        for m in &mut r {
            m.global_success_rate = Some(0.05);
        }
        assert_eq!(fired_at(&r, HealthRule::StuckAtRandom), Some(9));
    }

    #[test]
    fn rule_names_are_stable() {
        let names: Vec<&str> = HealthRule::ALL.iter().map(|r| r.name()).collect();
        assert_eq!(
            names,
            [
                "non-finite",
                "q-above-bound",
                "critic-loss-growing",
                "entropy-collapsed",
                "stuck-at-random",
                "blocks-swept",
                "stacks-unseen"
            ]
        );
        for r in HealthRule::ALL {
            assert!(!r.rule(&ctx()).contains('\n'));
        }
    }
}
