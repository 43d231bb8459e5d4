//! The learner of one worker: the SAC networks, the input normalisers, and the two things the
//! loop asks of them, an action for an observation and the gradients of one MC-HER batch.
//!
//! What the networks see (docs/learning.md#network-inputs): observations normalised by the running
//! statistics; semantic goals raw (+-1); continuous goals (desired and achieved alike)
//! normalised by the goal statistics. The networks then take `g - ag` themselves.

use crate::learn::agent::{AnySac, Batch as SacBatch, GoalObs, UpdateStats};
use crate::learn::train::buffer::ReplayBuffer;
use crate::learn::train::her::{sample_batch_weighted, Batch, ReplayClasses};
use crate::learn::train::normalizer::Normalizer;
use crate::sim::goals::{GoalKind, GoalLayout};
use crate::sim::rng::Rng;
use crate::sim::world::ACTION_LEN;

pub struct Learner {
    pub sac: AnySac,
    pub obs_norm: Normalizer,
    /// Continuous goals only.
    pub goal_norm: Option<Normalizer>,
    pub kind: GoalKind,
    pub layout: GoalLayout,
}

impl Learner {
    pub fn new(sac: AnySac, kind: GoalKind, layout: GoalLayout, obs_len: usize) -> Learner {
        Learner {
            sac,
            obs_norm: Normalizer::new(obs_len),
            goal_norm: (kind == GoalKind::Continuous)
                .then(|| Normalizer::new(layout.goal_len(kind))),
            kind,
            layout,
        }
    }

    /// Adds a stored episode's observations and (continuous) goals to the running sums.
    pub fn observe(&mut self, obs_rows: &[f32], goal_rows: &[f32]) {
        self.obs_norm.update(obs_rows);
        if let Some(n) = self.goal_norm.as_mut() {
            n.update(goal_rows);
        }
    }

    /// Refreshes the statistics the networks use (once per cycle, as the original).
    pub fn recompute(&mut self) {
        self.obs_norm.recompute();
        if let Some(n) = self.goal_norm.as_mut() {
            n.recompute();
        }
    }

    fn normalize_goals(&self, rows: &mut [f32]) {
        if let Some(n) = self.goal_norm.as_ref() {
            for row in rows.chunks_exact_mut(n.len()) {
                n.normalize(row);
            }
        }
    }

    /// The policy's action for raw inputs: `tanh(mean)` without `eps`, else the sample.
    pub fn act(&mut self, obs: &[f32], ag: &[f32], g: &[f32], eps: Option<&[f32]>) -> [f32; 4] {
        let mut obs = obs.to_vec();
        self.obs_norm.normalize(&mut obs);
        let (mut ag, mut g) = (ag.to_vec(), g.to_vec());
        self.normalize_goals(&mut ag);
        self.normalize_goals(&mut g);
        let x = GoalObs {
            obs: &obs,
            ag: &ag,
            g: &g,
            batch: 1,
        };
        let mut out = [0.0f32; ACTION_LEN];
        self.sac.act(&x, eps, &mut out);
        out
    }

    /// Samples an MC-HER batch of `n` transitions (episodes drawn by class with `classes`
    /// when given), normalises it and computes the SAC gradients into the networks' gradient
    /// buffers. Parameters are unchanged until [`AnySac::step`].
    #[allow(clippy::too_many_arguments)]
    pub fn gradients(
        &mut self,
        buffer: &ReplayBuffer,
        n: usize,
        her_future_p: f64,
        classes: Option<ReplayClasses>,
        batch_rng: &mut Rng,
        noise_rng: &mut Rng,
    ) -> UpdateStats {
        let mut b: Batch = sample_batch_weighted(
            buffer,
            self.kind,
            self.layout,
            n,
            her_future_p,
            classes,
            batch_rng,
        );
        let ol = self.obs_norm.len();
        for row in b
            .obs
            .chunks_exact_mut(ol)
            .chain(b.obs_next.chunks_exact_mut(ol))
        {
            self.obs_norm.normalize(row);
        }
        // The desired goal is relabelled before normalisation: relabelled and original
        // entries share one scale.
        let mut goal = std::mem::take(&mut b.goal);
        let mut ag = std::mem::take(&mut b.achieved);
        let mut ag_next = std::mem::take(&mut b.achieved_next);
        self.normalize_goals(&mut goal);
        self.normalize_goals(&mut ag);
        self.normalize_goals(&mut ag_next);
        let eps_next: Vec<f32> = (0..n * ACTION_LEN)
            .map(|_| noise_rng.normal_f32())
            .collect();
        let eps_pi: Vec<f32> = (0..n * ACTION_LEN)
            .map(|_| noise_rng.normal_f32())
            .collect();
        let batch = SacBatch {
            obs: &b.obs,
            ag: &ag,
            g: &goal,
            obs_next: &b.obs_next,
            ag_next: &ag_next,
            actions: &b.actions,
            rewards: &b.rewards,
            batch: n,
        };
        let mut stats = self.sac.gradients(&batch, &eps_next, &eps_pi);
        let entries = b.relabel_steps.iter().map(Vec::len).sum::<usize>();
        let relabelled = b
            .relabel_steps
            .iter()
            .flatten()
            .filter(|t| t.is_some())
            .count();
        stats.relabelled_share = relabelled as f32 / entries.max(1) as f32;
        stats
    }
}
