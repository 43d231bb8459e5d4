//! Soft actor-critic with twin critics, a fixed entropy weight and Polyak-averaged targets
//! (docs/learning.md#sac), in the PyTorch peer's order of operations.

use super::{
    Actor, Arch, Critic, Dims, DsActor, DsCritic, FlatActor, FlatCritic, GnActor, GnCritic,
    GoalObs, InSharedActor, InWiring, Pooling, RnActor, RnCritic, DIM_ACT,
};
use crate::learn::nn::{
    ensure_len, mse, mse_backward, polyak, tanh_gaussian_backward, tanh_gaussian_sample, Adam,
    AdamConfig, AdamStep, SampleTape,
};
use crate::sim::rng::Rng;

/// `n` contiguous ranges covering `0..len`, the first `len % n` one value longer.
pub fn part_ranges(len: usize, n: usize) -> Vec<std::ops::Range<usize>> {
    let n = n.max(1);
    let (base, extra) = (len / n, len % n);
    let mut start = 0;
    (0..n)
        .map(|i| {
            let end = start + base + usize::from(i < extra);
            let r = start..end;
            start = end;
            r
        })
        .collect()
}

/// `v` cut at the ends of `ranges` (contiguous from 0, covering `v`).
pub fn split_parts<'a, T>(
    mut v: &'a mut [T],
    ranges: &[std::ops::Range<usize>],
) -> Vec<&'a mut [T]> {
    let mut out = Vec::with_capacity(ranges.len());
    for r in ranges {
        let (part, rest) = std::mem::take(&mut v).split_at_mut(r.len());
        out.push(part);
        v = rest;
    }
    out
}

/// The next part of each of `K` vectors cut into parts.
fn next_parts<'a, const K: usize>(
    parts: &mut [std::vec::IntoIter<&'a mut [f32]>; K],
) -> [&'a mut [f32]; K] {
    std::array::from_fn(|i| parts[i].next().expect("as many parts of each"))
}

/// One of the parts of [`Sac::step_parts`]: a range of the actor's values (parameters,
/// gradient, Adam moments) and of the critic's (the same and the target's).
pub struct StepPart<'a> {
    actor_step: AdamStep<f32>,
    critic_step: AdamStep<f32>,
    /// Parameters, gradient, first and second moments.
    actor: [&'a mut [f32]; 4],
    critic: [&'a mut [f32]; 4],
    target: &'a mut [f32],
    /// Where the part's range of the critic starts.
    critic_start: usize,
    /// The Polyak weight when this step averages the target.
    polyak: Option<f64>,
    /// The critic's values the target copies (IN's shared edge stage).
    shared: std::ops::Range<usize>,
}

impl StepPart<'_> {
    /// The part's ranges of the actor's and the critic's gradients (to sum workers into).
    pub fn grads_mut(&mut self) -> (&mut [f32], &mut [f32]) {
        let [_, ag, _, _] = &mut self.actor;
        let [_, cg, _, _] = &mut self.critic;
        (ag, cg)
    }

    /// The part's ranges of the actor, critic and target parameters, after [`StepPart::apply`].
    pub fn params(&self) -> (&[f32], &[f32], &[f32]) {
        (self.actor[0], self.critic[0], self.target)
    }

    /// The step on the part's values, as [`Sac::step`] does it to each.
    pub fn apply(&mut self) {
        let [ap, ag, am, av] = &mut self.actor;
        self.actor_step.apply(ap, ag, am, av);
        let [cp, cg, cm, cv] = &mut self.critic;
        self.critic_step.apply(cp, cg, cm, cv);
        if let Some(p) = self.polyak {
            polyak(self.target, cp, p);
        }
        let (start, end) = (self.critic_start, self.critic_start + cp.len());
        let (from, to) = (self.shared.start.max(start), self.shared.end.min(end));
        if from < to {
            self.target[from - start..to - start].copy_from_slice(&cp[from - start..to - start]);
        }
    }
}

/// SAC's settings (docs/learning.md#sac).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SacConfig {
    /// Discount (the code's 0.98; the paper's table says 0.99).
    pub gamma: f64,
    /// Entropy weight: fixed, or the initial value when `tune_alpha`.
    pub alpha: f64,
    /// Tune log(alpha) by Adam towards `target_entropy` (off by default, as the paper).
    pub tune_alpha: bool,
    /// The entropy target of the tuning: -|A| = -4.
    pub target_entropy: f64,
    /// target <- polyak * target + (1 - polyak) * online.
    pub polyak: f64,
    /// The target critic is averaged every this many updates.
    pub target_every: u64,
    /// Adam for actor and critic alike.
    pub adam: AdamConfig,
}

impl Default for SacConfig {
    fn default() -> Self {
        SacConfig {
            gamma: 0.98,
            alpha: 0.2,
            tune_alpha: false,
            target_entropy: -(DIM_ACT as f64),
            polyak: 0.95,
            target_every: 2,
            adam: AdamConfig::default(),
        }
    }
}

/// One replay batch, row-major: obs / obs_next (batch x obs), ag / g / ag_next
/// (batch x goal), actions (batch x 4), rewards (batch). The desired goal `g` is the same for
/// both steps of a transition.
#[derive(Clone, Copy, Debug)]
pub struct Batch<'a> {
    pub obs: &'a [f32],
    pub ag: &'a [f32],
    pub g: &'a [f32],
    pub obs_next: &'a [f32],
    pub ag_next: &'a [f32],
    pub actions: &'a [f32],
    pub rewards: &'a [f32],
    pub batch: usize,
}

impl Batch<'_> {
    /// Panics unless every array has the shape `dims` and `batch` imply.
    pub fn check(&self, dims: Dims) {
        let n = self.batch;
        let shapes = [
            ("obs", self.obs.len(), n * dims.obs()),
            ("obs_next", self.obs_next.len(), n * dims.obs()),
            ("ag", self.ag.len(), n * dims.goal()),
            ("g", self.g.len(), n * dims.goal()),
            ("ag_next", self.ag_next.len(), n * dims.goal()),
            ("actions", self.actions.len(), n * DIM_ACT),
            ("rewards", self.rewards.len(), n),
        ];
        for (name, len, want) in shapes {
            assert_eq!(
                len, want,
                "batch array {name}: {len} values, expected {want}"
            );
        }
    }
}

/// What one update's batch says about the learner, before its steps: the two losses and the
/// signals a failed run is diagnosed by. Workers combine them field by field as
/// [`UpdateStats::COMBINE`] says (the mean over workers, or the largest or smallest).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UpdateStats {
    /// mse(q1, y) + mse(q2, y).
    pub critic_loss: f32,
    /// mean(alpha log pi - min(q1_pi, q2_pi)).
    pub policy_loss: f32,
    /// The policy's entropy estimate on the batch: -mean log pi(a|s) of its samples (nats,
    /// tanh correction included).
    pub entropy: f32,
    /// Mean of Q1 and Q2 on the batch's stored actions.
    pub q_mean: f32,
    /// Largest of Q1 and Q2 on the stored actions.
    pub q_max: f32,
    /// Share of those Q values (both critics) above the largest possible return,
    /// n_blocks / (1 - gamma): the reward of a step is at most the number of blocks.
    pub q_above_bound: f32,
    /// Smallest and largest critic target y.
    pub target_min: f32,
    pub target_max: f32,
    /// Share of (transition, block) goal entries MC-HER relabelled in the batch (set by the
    /// sampler; 0 from [`Sac::gradients`]).
    pub relabelled_share: f32,
}

/// How a field of [`UpdateStats`] combines over workers.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Combine {
    /// Summed in worker order, then divided by the workers with data.
    Mean,
    Max,
    Min,
}

impl Combine {
    /// The value a worker without data contributes.
    pub fn identity(self) -> f32 {
        match self {
            Combine::Mean => -0.0,
            Combine::Max => f32::NEG_INFINITY,
            Combine::Min => f32::INFINITY,
        }
    }

    /// `acc` combined with `v` (a NaN wins a max or min: it must not hide).
    pub fn fold(self, acc: f32, v: f32) -> f32 {
        match self {
            Combine::Mean => acc + v,
            Combine::Max if acc.is_nan() || v.is_nan() => f32::NAN,
            Combine::Max => acc.max(v),
            Combine::Min if acc.is_nan() || v.is_nan() => f32::NAN,
            Combine::Min => acc.min(v),
        }
    }
}

impl UpdateStats {
    /// Number of fields.
    pub const LEN: usize = 9;
    /// How each field, in [`UpdateStats::to_array`]'s order, combines over workers.
    pub const COMBINE: [Combine; UpdateStats::LEN] = [
        Combine::Mean,
        Combine::Mean,
        Combine::Mean,
        Combine::Mean,
        Combine::Max,
        Combine::Mean,
        Combine::Min,
        Combine::Max,
        Combine::Mean,
    ];

    pub fn to_array(&self) -> [f32; UpdateStats::LEN] {
        [
            self.critic_loss,
            self.policy_loss,
            self.entropy,
            self.q_mean,
            self.q_max,
            self.q_above_bound,
            self.target_min,
            self.target_max,
            self.relabelled_share,
        ]
    }

    pub fn from_array(a: [f32; UpdateStats::LEN]) -> UpdateStats {
        UpdateStats {
            critic_loss: a[0],
            policy_loss: a[1],
            entropy: a[2],
            q_mean: a[3],
            q_max: a[4],
            q_above_bound: a[5],
            target_min: a[6],
            target_max: a[7],
            relabelled_share: a[8],
        }
    }

    /// What a worker without data contributes to the combination.
    pub fn identity_array() -> [f32; UpdateStats::LEN] {
        UpdateStats::COMBINE.map(Combine::identity)
    }

    /// The combination of the workers' stats, `None` for a worker without data, in worker
    /// order: the combined sums and extremes, and how many workers had data.
    pub fn combine(stats: &[Option<UpdateStats>]) -> ([f32; UpdateStats::LEN], usize) {
        let mut acc = UpdateStats::identity_array();
        let mut with_data = 0;
        for s in stats.iter().flatten() {
            for (i, v) in s.to_array().into_iter().enumerate() {
                acc[i] = UpdateStats::COMBINE[i].fold(acc[i], v);
            }
            with_data += 1;
        }
        (acc, with_data)
    }

    /// The run's stats from the combined values of `with_data` workers: the sums divided.
    pub fn finish(acc: [f32; UpdateStats::LEN], with_data: f32) -> UpdateStats {
        let k = with_data.max(1.0);
        let mut a = acc;
        for (v, c) in a.iter_mut().zip(UpdateStats::COMBINE) {
            if c == Combine::Mean {
                *v /= k;
            }
        }
        UpdateStats::from_array(a)
    }
}

/// Tapes and scratch of one update, allocated on the first update and reused.
#[derive(Default)]
struct Workspace<AT, CT> {
    actor_next: AT,
    actor_pi: AT,
    actor_act: AT,
    critic_target: CT,
    critic_pi: CT,
    critic_data: CT,
    sample_next: SampleTape<f32>,
    sample_pi: SampleTape<f32>,
    sample_act: SampleTape<f32>,
    /// The critic target y (batch).
    y: Vec<f32>,
    dq1: Vec<f32>,
    dq2: Vec<f32>,
    d_pi: Vec<f32>,
    d_logp: Vec<f32>,
    d_mean: Vec<f32>,
    d_log_std: Vec<f32>,
}

/// An actor, twin critics, the target critics and both optimisers.
pub struct Sac<A: Actor, C: Critic> {
    pub config: SacConfig,
    pub actor: A,
    pub critic: C,
    /// Flat parameter vectors in the networks' layouts (PyTorch state_dict names and shapes).
    pub actor_params: Vec<f32>,
    pub critic_params: Vec<f32>,
    pub target_params: Vec<f32>,
    /// Gradients of the last update: of the policy loss (actor) and of the critic loss.
    pub actor_grad: Vec<f32>,
    pub critic_grad: Vec<f32>,
    /// log(alpha), tuned when `config.tune_alpha`, and its gradient of the last update.
    pub log_alpha: f32,
    pub alpha_grad: f32,
    actor_opt: Adam<f32>,
    critic_opt: Adam<f32>,
    alpha_opt: Adam<f32>,
    /// Updates done so far.
    pub updates: u64,
    ws: Workspace<A::Tape, C::Tape>,
}

impl<A: Actor, C: Critic> Sac<A, C> {
    /// Fresh networks initialised from `seed` (Xavier-uniform, zero biases; PyTorch's default
    /// for the attention layers); the target critic starts as a copy of the critic.
    pub fn new(actor: A, critic: C, config: SacConfig, seed: u64) -> Sac<A, C> {
        let actor_params = actor.layout().init(&mut Rng::derive(seed, "actor-init", 0));
        let critic_params = critic
            .layout()
            .init(&mut Rng::derive(seed, "critic-init", 0));
        let (na, nc) = (actor_params.len(), critic_params.len());
        Sac {
            config,
            actor,
            critic,
            target_params: critic_params.clone(),
            actor_params,
            critic_params,
            actor_grad: vec![0.0; na],
            critic_grad: vec![0.0; nc],
            log_alpha: (config.alpha as f32).ln(),
            alpha_grad: 0.0,
            actor_opt: Adam::new(na, config.adam),
            critic_opt: Adam::new(nc, config.adam),
            alpha_opt: Adam::new(1, config.adam),
            updates: 0,
            ws: Workspace::default(),
        }
    }

    /// Copy the critic into the target critic (after loading weights).
    pub fn sync_target(&mut self) {
        self.target_params.copy_from_slice(&self.critic_params);
    }

    /// The critic target y of the last update (batch values).
    pub fn last_target(&self) -> &[f32] {
        &self.ws.y
    }

    /// One SAC update on `b`, with the standard-normal noise of the two policy samples:
    /// `eps_next` for a' ~ pi(s') in the target, `eps_pi` for pi(s) in the policy loss
    /// (batch x 4 each): [`Sac::gradients`], then [`Sac::step`].
    pub fn update(&mut self, b: &Batch, eps_next: &[f32], eps_pi: &[f32]) -> UpdateStats {
        let stats = self.gradients(b, eps_next, eps_pi);
        self.step();
        stats
    }

    /// The first half of an update: both losses and their gradients (into `actor_grad` and
    /// `critic_grad`), every parameter unchanged. Workers sum these before [`Sac::step`].
    pub fn gradients(&mut self, b: &Batch, eps_next: &[f32], eps_pi: &[f32]) -> UpdateStats {
        let n = b.batch;
        b.check(self.actor.dims());
        assert_eq!(eps_next.len(), n * DIM_ACT, "eps_next");
        assert_eq!(eps_pi.len(), n * DIM_ACT, "eps_pi");
        let gamma = self.config.gamma as f32;
        let alpha = self.alpha();
        let ws = &mut self.ws;
        for buf in [&mut ws.y, &mut ws.dq1, &mut ws.dq2, &mut ws.d_logp] {
            ensure_len(buf, n);
        }
        for buf in [&mut ws.d_pi, &mut ws.d_mean, &mut ws.d_log_std] {
            ensure_len(buf, n * DIM_ACT);
        }
        let now = GoalObs {
            obs: b.obs,
            ag: b.ag,
            g: b.g,
            batch: n,
        };
        let next = GoalObs {
            obs: b.obs_next,
            ag: b.ag_next,
            g: b.g,
            batch: n,
        };

        // 1. Critic target, no gradients: a' ~ pi(.|s'), y = r + gamma (min Q'(s', a') -
        //    alpha log pi(a'|s')), with the *target* critic. No done mask (docs/goals.md#rewards).
        self.actor.forward(
            &self.actor_params,
            &self.critic_params,
            &next,
            &mut ws.actor_next,
        );
        let (mean, log_std) = self.actor.head(&ws.actor_next, n);
        tanh_gaussian_sample(mean, log_std, eps_next, n, DIM_ACT, &mut ws.sample_next);
        self.critic.forward(
            &self.target_params,
            &next,
            &ws.sample_next.action,
            &mut ws.critic_target,
        );
        let (q1t, q2t) = self.critic.q(&ws.critic_target, n);
        for i in 0..n {
            ws.y[i] = b.rewards[i] + gamma * (q1t[i].min(q2t[i]) - alpha * ws.sample_next.logp[i]);
        }

        // 2. Policy loss: pi ~ pi(.|s) (reparameterised) through the online critic.
        self.actor.forward(
            &self.actor_params,
            &self.critic_params,
            &now,
            &mut ws.actor_pi,
        );
        let (mean, log_std) = self.actor.head(&ws.actor_pi, n);
        tanh_gaussian_sample(mean, log_std, eps_pi, n, DIM_ACT, &mut ws.sample_pi);
        self.critic.forward(
            &self.critic_params,
            &now,
            &ws.sample_pi.action,
            &mut ws.critic_pi,
        );
        let (q1_pi, q2_pi) = self.critic.q(&ws.critic_pi, n);
        let mut policy_loss = 0.0f64;
        for i in 0..n {
            policy_loss += (alpha * ws.sample_pi.logp[i] - q1_pi[i].min(q2_pi[i])) as f64;
        }
        let policy_loss = (policy_loss / n as f64) as f32;

        // 3. Critic loss on the stored actions (before any step, as in the peer).
        self.critic
            .forward(&self.critic_params, &now, b.actions, &mut ws.critic_data);
        let (q1, q2) = self.critic.q(&ws.critic_data, n);
        let critic_loss = mse(q1, &ws.y[..n]) + mse(q2, &ws.y[..n]);
        // The batch's signals, read before any backward pass (nothing depends on them).
        let bound = self.actor.dims().n_obj as f32 / (1.0 - gamma);
        let (mut q_sum, mut q_max, mut above) = (0.0f64, f32::NEG_INFINITY, 0usize);
        for &q in q1.iter().chain(q2.iter()) {
            q_sum += f64::from(q);
            q_max = Combine::Max.fold(q_max, q);
            above += usize::from(q > bound);
        }
        let y = &ws.y[..n];
        let target_min = y
            .iter()
            .fold(f32::INFINITY, |a, &v| Combine::Min.fold(a, v));
        let target_max = y
            .iter()
            .fold(f32::NEG_INFINITY, |a, &v| Combine::Max.fold(a, v));

        // 4. Actor gradient. d(policy loss) flows into the actor through the critic's input
        //    gradient only: the critic's parameters get no gradient and no step from it.
        let inv_n = 1.0 / n as f32;
        for i in 0..n {
            ws.d_logp[i] = alpha * inv_n;
            // d min(a, b): the smaller one takes the gradient; a tie splits it (PyTorch).
            let (d1, d2) = min_grad(q1_pi[i], q2_pi[i], -inv_n);
            ws.dq1[i] = d1;
            ws.dq2[i] = d2;
        }
        self.critic.backward(
            &self.critic_params,
            None,
            n,
            &mut ws.critic_pi,
            &ws.dq1,
            &ws.dq2,
            Some(&mut ws.d_pi),
        );
        tanh_gaussian_backward(
            &ws.sample_pi,
            &ws.d_pi,
            &ws.d_logp,
            n,
            DIM_ACT,
            &mut ws.d_mean,
            &mut ws.d_log_std,
        );
        self.actor_grad.fill(0.0);
        self.actor.backward(
            &self.actor_params,
            &mut self.actor_grad,
            n,
            &mut ws.actor_pi,
            &ws.d_mean,
            &ws.d_log_std,
        );

        // 5. Critic gradient of mse(q1, y) + mse(q2, y), from the same (unchanged) critic.
        let (q1, q2) = self.critic.q(&ws.critic_data, n);
        mse_backward(q1, &ws.y[..n], &mut ws.dq1);
        mse_backward(q2, &ws.y[..n], &mut ws.dq2);
        self.critic_grad.fill(0.0);
        self.critic.backward(
            &self.critic_params,
            Some(&mut self.critic_grad),
            n,
            &mut ws.critic_data,
            &ws.dq1,
            &ws.dq2,
            None,
        );
        // 6. Entropy tuning: d/d(log alpha) of -log alpha * mean(log pi + target), with
        //    log pi detached.
        self.alpha_grad = if self.config.tune_alpha {
            let mean_logp = ws.sample_pi.logp[..n]
                .iter()
                .map(|&v| f64::from(v))
                .sum::<f64>()
                / n as f64;
            -(mean_logp + self.config.target_entropy) as f32
        } else {
            0.0
        };
        let entropy = -(ws.sample_pi.logp[..n]
            .iter()
            .map(|&v| f64::from(v))
            .sum::<f64>()
            / n as f64) as f32;
        UpdateStats {
            critic_loss,
            policy_loss,
            entropy,
            q_mean: (q_sum / (2 * n) as f64) as f32,
            q_max,
            q_above_bound: above as f32 / (2 * n) as f32,
            target_min,
            target_max,
            relabelled_share: 0.0,
        }
    }

    /// The entropy weight in use.
    pub fn alpha(&self) -> f32 {
        if self.config.tune_alpha {
            self.log_alpha.exp()
        } else {
            self.config.alpha as f32
        }
    }

    /// Adam states of actor, critic and log(alpha): (t, m, v) each.
    pub fn optimizer_state(&self) -> [(u64, &[f32], &[f32]); 3] {
        [&self.actor_opt, &self.critic_opt, &self.alpha_opt].map(|o| {
            let (m, v) = o.moments();
            (o.t, m, v)
        })
    }

    /// Restores what [`Sac::optimizer_state`] returned.
    pub fn set_optimizer_state(&mut self, state: [(u64, &[f32], &[f32]); 3]) {
        for (o, (t, m, v)) in [
            &mut self.actor_opt,
            &mut self.critic_opt,
            &mut self.alpha_opt,
        ]
        .into_iter()
        .zip(state)
        {
            o.set_moments(t, m, v);
        }
    }

    /// The second half of an update: one Adam step of actor and critic on `actor_grad` and
    /// `critic_grad` (one worker's, or the sum over workers), then every `target_every`
    /// updates the Polyak average of the target critic. The critic's parameters the actor
    /// reads (IN's shared edge stage, [`Actor::shared_critic_params`]) are not averaged: the
    /// target takes the online ones after every step, so it reads the online edge features.
    pub fn step(&mut self) {
        // One part over every value: the step is written once, in `step_parts`.
        for mut part in self.step_parts(1) {
            part.apply();
        }
    }

    /// [`Sac::step`] split into `n` parts over disjoint ranges of the parameters
    /// ([`part_ranges`]), to apply on `n` threads: the step counts, the entropy weight's step
    /// and the Adam coefficients happen here, once; each part's [`StepPart::apply`] then does
    /// to every value of its range what `step` does to it, so the parts together give the
    /// same bytes as `step`.
    pub fn step_parts(&mut self, n: usize) -> Vec<StepPart<'_>> {
        let actor_step = self.actor_opt.advance();
        let critic_step = self.critic_opt.advance();
        if self.config.tune_alpha {
            let mut la = [self.log_alpha];
            self.alpha_opt.step(&mut la, &[self.alpha_grad]);
            self.log_alpha = la[0];
        }
        self.updates += 1;
        let polyak_now =
            (self.updates % self.config.target_every == 0).then_some(self.config.polyak);
        let shared = self.actor.shared_critic_params();
        let (na, nc) = (self.actor_params.len(), self.critic_params.len());
        let (am, av) = self.actor_opt.moments_mut();
        let (cm, cv) = self.critic_opt.moments_mut();
        let (ar, cr) = (part_ranges(na, n), part_ranges(nc, n));
        let mut actor = [
            split_parts(&mut self.actor_params, &ar),
            split_parts(&mut self.actor_grad, &ar),
            split_parts(am, &ar),
            split_parts(av, &ar),
        ]
        .map(Vec::into_iter);
        let mut critic = [
            split_parts(&mut self.critic_params, &cr),
            split_parts(&mut self.critic_grad, &cr),
            split_parts(cm, &cr),
            split_parts(cv, &cr),
            split_parts(&mut self.target_params, &cr),
        ]
        .map(Vec::into_iter);
        cr.iter()
            .map(|r| {
                let [ap, ag, am, av] = next_parts(&mut actor);
                let [cp, cg, cm, cv, tp] = next_parts(&mut critic);
                StepPart {
                    actor_step,
                    critic_step,
                    actor: [ap, ag, am, av],
                    critic: [cp, cg, cm, cv],
                    target: tp,
                    critic_start: r.start,
                    polyak: polyak_now,
                    shared: shared.clone(),
                }
            })
            .collect()
    }

    /// The policy's action for each row of `x` (batch x 4): `tanh(mean)` when `eps` is `None`
    /// (deterministic evaluation), else the sample `tanh(mean + eps std)`.
    pub fn act(&mut self, x: &GoalObs, eps: Option<&[f32]>, out: &mut [f32]) {
        let n = x.batch;
        self.actor.forward(
            &self.actor_params,
            &self.critic_params,
            x,
            &mut self.ws.actor_act,
        );
        let (mean, log_std) = self.actor.head(&self.ws.actor_act, n);
        match eps {
            None => {
                for (o, &m) in out[..n * DIM_ACT].iter_mut().zip(mean) {
                    *o = m.tanh();
                }
            }
            Some(eps) => {
                let tape = &mut self.ws.sample_act;
                tanh_gaussian_sample(mean, log_std, eps, n, DIM_ACT, tape);
                out[..n * DIM_ACT].copy_from_slice(&tape.action[..n * DIM_ACT]);
            }
        }
    }

    /// Online twin Q values of `act` (batch x 4) in `x`, into `q1` and `q2`.
    pub fn q_values(&mut self, x: &GoalObs, act: &[f32], q1: &mut [f32], q2: &mut [f32]) {
        let n = x.batch;
        self.critic
            .forward(&self.critic_params, x, act, &mut self.ws.critic_pi);
        let (a, b) = self.critic.q(&self.ws.critic_pi, n);
        q1[..n].copy_from_slice(a);
        q2[..n].copy_from_slice(b);
    }
}

/// Gradient of `min(a, b)` times `g`: to the smaller argument; split in half on a tie.
fn min_grad(a: f32, b: f32, g: f32) -> (f32, f32) {
    if a < b {
        (g, 0.0)
    } else if b < a {
        (0.0, g)
    } else {
        (0.5 * g, 0.5 * g)
    }
}

/// A SAC learner of any architecture.
#[allow(clippy::large_enum_variant)] // one long-lived value; the GN tapes are just bigger
pub enum AnySac {
    Flat(Sac<FlatActor, FlatCritic>),
    Rn(Sac<RnActor, RnCritic>),
    Gn(Sac<GnActor, GnCritic>),
    /// The interaction network with the separate wiring: GN's networks without globals on
    /// the edges.
    In(Sac<GnActor, GnCritic>),
    /// The interaction network with the shared wiring: the actor reads the critic's edge stage.
    InShared(Sac<InSharedActor, GnCritic>),
    Ds(Sac<DsActor, DsCritic>),
}

/// Run `$body` with `$s` bound to the concrete learner.
macro_rules! with_sac {
    ($any:expr, $s:ident => $body:expr) => {
        match $any {
            AnySac::Flat($s) => $body,
            AnySac::Rn($s) => $body,
            AnySac::Gn($s) => $body,
            AnySac::In($s) => $body,
            AnySac::InShared($s) => $body,
            AnySac::Ds($s) => $body,
        }
    };
}

impl AnySac {
    pub fn new(arch: Arch, dims: Dims, config: SacConfig, seed: u64) -> AnySac {
        AnySac::with_pooling(arch, dims, Pooling::Attention, config, seed)
    }

    /// Like [`AnySac::new`], the graph networks pooling every set with `pooling` (Flat has no
    /// sets and ignores it).
    pub fn with_pooling(
        arch: Arch,
        dims: Dims,
        pooling: Pooling,
        config: SacConfig,
        seed: u64,
    ) -> AnySac {
        match arch {
            Arch::Flat => AnySac::Flat(Sac::new(
                FlatActor::new(dims),
                FlatCritic::new(dims),
                config,
                seed,
            )),
            Arch::Rn => AnySac::Rn(Sac::new(
                RnActor::with_pooling(dims, pooling),
                RnCritic::with_pooling(dims, pooling),
                config,
                seed,
            )),
            Arch::Gn => AnySac::Gn(Sac::new(
                GnActor::with_options(dims, true, pooling),
                GnCritic::with_options(dims, true, pooling),
                config,
                seed,
            )),
            Arch::In => match dims.in_wiring {
                InWiring::Shared => AnySac::InShared(Sac::new(
                    InSharedActor::with_pooling(dims, pooling),
                    GnCritic::with_options(dims, false, pooling),
                    config,
                    seed,
                )),
                InWiring::Separate => AnySac::In(Sac::new(
                    GnActor::with_options(dims, false, pooling),
                    GnCritic::with_options(dims, false, pooling),
                    config,
                    seed,
                )),
            },
            Arch::Ds => AnySac::Ds(Sac::new(
                DsActor::with_pooling(dims, pooling),
                DsCritic::with_pooling(dims, pooling),
                config,
                seed,
            )),
        }
    }

    pub fn arch(&self) -> Arch {
        match self {
            AnySac::Flat(_) => Arch::Flat,
            AnySac::Rn(_) => Arch::Rn,
            AnySac::Gn(_) => Arch::Gn,
            AnySac::In(_) | AnySac::InShared(_) => Arch::In,
            AnySac::Ds(_) => Arch::Ds,
        }
    }

    /// (actor, critic) parameter counts.
    pub fn param_counts(&self) -> (usize, usize) {
        with_sac!(self, s => (s.actor_params.len(), s.critic_params.len()))
    }

    pub fn update(&mut self, b: &Batch, eps_next: &[f32], eps_pi: &[f32]) -> UpdateStats {
        with_sac!(self, s => s.update(b, eps_next, eps_pi))
    }

    pub fn act(&mut self, x: &GoalObs, eps: Option<&[f32]>, out: &mut [f32]) {
        with_sac!(self, s => s.act(x, eps, out))
    }

    pub fn gradients(&mut self, b: &Batch, eps_next: &[f32], eps_pi: &[f32]) -> UpdateStats {
        with_sac!(self, s => s.gradients(b, eps_next, eps_pi))
    }

    pub fn step(&mut self) {
        with_sac!(self, s => s.step())
    }

    /// [`Sac::step_parts`].
    pub fn step_parts(&mut self, n: usize) -> Vec<StepPart<'_>> {
        with_sac!(self, s => s.step_parts(n))
    }

    /// The (actor, critic) gradients to read and the (actor, critic, target) parameters to
    /// write, at once (a replica's side of a parallel step).
    #[allow(clippy::type_complexity)]
    pub fn grads_and_params_mut(
        &mut self,
    ) -> ((&[f32], &[f32]), (&mut [f32], &mut [f32], &mut [f32])) {
        with_sac!(self, s => (
            (&s.actor_grad[..], &s.critic_grad[..]),
            (&mut s.actor_params[..], &mut s.critic_params[..], &mut s.target_params[..]),
        ))
    }

    /// (actor, critic) gradients of the last [`AnySac::gradients`].
    pub fn grads_mut(&mut self) -> (&mut [f32], &mut [f32]) {
        with_sac!(self, s => (&mut s.actor_grad[..], &mut s.critic_grad[..]))
    }

    /// Actor, critic and target parameters.
    pub fn params(&self) -> (&[f32], &[f32], &[f32]) {
        with_sac!(self, s => (&s.actor_params[..], &s.critic_params[..], &s.target_params[..]))
    }

    /// Mutable actor, critic and target parameters (broadcast, checkpoint loading).
    pub fn params_mut(&mut self) -> (&mut [f32], &mut [f32], &mut [f32]) {
        with_sac!(self, s => (
            &mut s.actor_params[..],
            &mut s.critic_params[..],
            &mut s.target_params[..],
        ))
    }

    /// Updates done so far.
    pub fn updates(&self) -> u64 {
        with_sac!(self, s => s.updates)
    }

    /// The gradient of log(alpha) of the last update (0 unless tuning).
    pub fn alpha_grad_mut(&mut self) -> &mut f32 {
        with_sac!(self, s => &mut s.alpha_grad)
    }

    pub fn alpha(&self) -> f32 {
        with_sac!(self, s => s.alpha())
    }

    /// (log alpha, updates done): the scalar state besides parameters and optimisers.
    pub fn scalars(&self) -> (f32, u64) {
        with_sac!(self, s => (s.log_alpha, s.updates))
    }

    pub fn set_scalars(&mut self, log_alpha: f32, updates: u64) {
        with_sac!(self, s => {
            s.log_alpha = log_alpha;
            s.updates = updates;
        })
    }

    pub fn optimizer_state(&self) -> [(u64, &[f32], &[f32]); 3] {
        with_sac!(self, s => s.optimizer_state())
    }

    pub fn set_optimizer_state(&mut self, state: [(u64, &[f32], &[f32]); 3]) {
        with_sac!(self, s => s.set_optimizer_state(state))
    }

    pub fn q_values(&mut self, x: &GoalObs, act: &[f32], q1: &mut [f32], q2: &mut [f32]) {
        with_sac!(self, s => s.q_values(x, act, q1, q2))
    }
}
