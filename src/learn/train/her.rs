//! Multi-criteria hindsight experience replay (docs/learning.md#mc-her): for each sampled
//! transition and for each block independently, with probability `future_p` (0.8, "k = 4
//! future"), the block's goal entries (its 12 predicate entries, or its 3 coordinates) are
//! overwritten with what was achieved at a future step t' in [t+1, T]; the reward is then
//! recomputed on the relabelled goal.

use crate::learn::train::buffer::ReplayBuffer;
use crate::sim::goals::{self, GoalKind, GoalLayout};
use crate::sim::rng::Rng;

/// Probability of relabelling one block: 1 - 1 / (1 + k) with k = 4.
pub const FUTURE_P: f64 = 0.8;

/// A batch of transitions, row-major, `n` rows.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Batch {
    pub n: usize,
    pub obs: Vec<f32>,
    pub obs_next: Vec<f32>,
    pub achieved: Vec<f32>,
    pub achieved_next: Vec<f32>,
    /// The (relabelled) goals.
    pub goal: Vec<f32>,
    pub actions: Vec<f32>,
    pub rewards: Vec<f32>,
    /// Where each row came from: (episode slot, t), and the t' chosen for each block (None
    /// where the block kept the episode's goal). For tests and diagnostics.
    pub origin: Vec<(usize, usize)>,
    pub relabel_steps: Vec<Vec<Option<usize>>>,
}

/// Samples `n` transitions uniformly (episode, then step) and relabels them.
pub fn sample_batch(
    buffer: &ReplayBuffer,
    kind: GoalKind,
    layout: GoalLayout,
    n: usize,
    future_p: f64,
    rng: &mut Rng,
) -> Batch {
    sample_batch_weighted(buffer, kind, layout, n, future_p, None, rng)
}

/// How replay batches draw their episodes by class (the curriculum's, docs/curriculum.md).
#[derive(Clone, Copy, Debug)]
pub struct ReplayClasses<'a> {
    /// Probability of each class.
    pub p: &'a [f64],
    /// A class the buffer holds no episode of: when drawn, an episode drawn uniformly instead
    /// (the original); false: such classes are never drawn (the others renormalised).
    pub absent_uniform: bool,
}

/// Draws a buffer slot: uniformly, or first a class and then an episode of that class
/// uniformly ([`ReplayClasses`]).
struct SlotDraw {
    /// Slots of each class (absent classes included when they fall back to uniform), and the
    /// class probabilities; empty: uniform.
    by_class: Vec<(Vec<usize>, f64)>,
}

impl SlotDraw {
    fn new(buffer: &ReplayBuffer, classes: Option<ReplayClasses>) -> SlotDraw {
        let Some(ReplayClasses { p, absent_uniform }) = classes else {
            return SlotDraw { by_class: vec![] };
        };
        let mut slots = vec![Vec::new(); p.len()];
        for i in 0..buffer.len() {
            let c = buffer.episode(i).class;
            assert!(c < p.len(), "episode class {c} without a probability");
            slots[c].push(i);
        }
        let by_class: Vec<(Vec<usize>, f64)> = slots
            .into_iter()
            .zip(p.iter().copied())
            .filter(|(s, w)| (absent_uniform || !s.is_empty()) && *w > 0.0)
            .collect();
        SlotDraw { by_class }
    }

    fn draw(&self, buffer: &ReplayBuffer, rng: &mut Rng) -> usize {
        if self.by_class.is_empty() {
            return rng.index(buffer.len());
        }
        let weights: Vec<f64> = self.by_class.iter().map(|(_, w)| *w).collect();
        let k = crate::learn::train::curriculum::sample_categorical(&weights, rng);
        let slots = &self.by_class[k].0;
        if slots.is_empty() {
            // A class not (yet) in the buffer: the original's fallback.
            return rng.index(buffer.len());
        }
        slots[rng.index(slots.len())]
    }
}

/// [`sample_batch`], the episodes drawn by class with `classes` when given (the curriculum's
/// replay probabilities, docs/curriculum.md); uniformly otherwise, or when no class with a
/// positive probability is held.
pub fn sample_batch_weighted(
    buffer: &ReplayBuffer,
    kind: GoalKind,
    layout: GoalLayout,
    n: usize,
    future_p: f64,
    classes: Option<ReplayClasses>,
    rng: &mut Rng,
) -> Batch {
    assert!(!buffer.is_empty(), "sampling from an empty buffer");
    let draw = SlotDraw::new(buffer, classes);
    let shape = buffer.shape();
    let (ol, gl, al, steps) = (shape.obs_len, shape.goal_len, shape.action_len, shape.steps);
    let mut b = Batch {
        n,
        ..Batch::default()
    };
    for _ in 0..n {
        let slot = draw.draw(buffer, rng);
        let ep = buffer.episode(slot);
        let t = rng.index(steps);
        let mut goal = ep.goal.clone();
        let chosen = relabel_blocks(ep, t, kind, layout, future_p, rng, &mut goal);
        // The easy-to-get-wrong line: the reward of transition t is judged on the
        // configuration *after* the step (achieved[t + 1]) against the relabelled goal.
        let reward = goals::reward(kind, layout, ep.achieved_at(t + 1, gl), &goal);
        b.obs.extend_from_slice(ep.obs_at(t, ol));
        b.obs_next.extend_from_slice(ep.obs_at(t + 1, ol));
        b.achieved.extend_from_slice(ep.achieved_at(t, gl));
        b.achieved_next.extend_from_slice(ep.achieved_at(t + 1, gl));
        b.actions.extend_from_slice(ep.action_at(t, al));
        b.goal.extend_from_slice(&goal);
        b.rewards.push(reward);
        b.origin.push((slot, t));
        b.relabel_steps.push(chosen);
    }
    b
}

/// The desired goal of every transition of `ep`, each block relabelled as a batch would be
/// (probability `future_p`, a future step t' in [t + 1, T]): what the original's goal
/// normaliser is fed. `steps x goal_len` values, in step order.
pub fn relabelled_goals(
    ep: &crate::learn::train::buffer::StoredEpisode,
    kind: GoalKind,
    layout: GoalLayout,
    future_p: f64,
    rng: &mut Rng,
) -> Vec<f32> {
    let gl = layout.goal_len(kind);
    let mut out = Vec::with_capacity(ep.steps * gl);
    for t in 0..ep.steps {
        let mut goal = ep.goal.clone();
        relabel_blocks(ep, t, kind, layout, future_p, rng, &mut goal);
        out.extend_from_slice(&goal);
    }
    out
}

/// MC-HER on the goal of transition `t` of `ep`: each block independently, with probability
/// `future_p`, gets its entries from the achieved goal at a future step t' in [t + 1, T]. The
/// t' chosen for each block (`None` where it kept the episode's goal).
fn relabel_blocks(
    ep: &crate::learn::train::buffer::StoredEpisode,
    t: usize,
    kind: GoalKind,
    layout: GoalLayout,
    future_p: f64,
    rng: &mut Rng,
    goal: &mut [f32],
) -> Vec<Option<usize>> {
    let gl = layout.goal_len(kind);
    (0..layout.n_blocks)
        .map(|block| {
            rng.bernoulli(future_p).then(|| {
                // t' in [t + 1, T]: achieved[t'] is the configuration after step t' - 1.
                let future = t + 1 + rng.index(ep.steps - t);
                goals::copy_block_entries(kind, layout, block, ep.achieved_at(future, gl), goal);
                future
            })
        })
        .collect()
}
