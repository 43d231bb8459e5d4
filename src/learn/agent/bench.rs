//! Throughput of SAC updates, measured the way the PyTorch peer measures its own.

use std::time::Instant;

use super::{AnySac, Arch, Batch, Dims, GoalObs, Pooling, SacConfig, DIM_ACT};
use crate::sim::rng::Rng;

/// A batch that owns its arrays (see [`Batch`] for the shapes).
#[derive(Clone, Debug, PartialEq)]
pub struct OwnedBatch {
    pub obs: Vec<f32>,
    pub ag: Vec<f32>,
    pub g: Vec<f32>,
    pub obs_next: Vec<f32>,
    pub ag_next: Vec<f32>,
    pub actions: Vec<f32>,
    pub rewards: Vec<f32>,
    pub batch: usize,
}

impl OwnedBatch {
    pub fn view(&self) -> Batch<'_> {
        Batch {
            obs: &self.obs,
            ag: &self.ag,
            g: &self.g,
            obs_next: &self.obs_next,
            ag_next: &self.ag_next,
            actions: &self.actions,
            rewards: &self.rewards,
            batch: self.batch,
        }
    }
}

/// A synthetic batch drawn like the peer's `random_batch`: standard-normal observations, the
/// next ones 0.01 away, +-1 goals, uniform actions, rewards 0 or -1.
pub fn random_batch(dims: Dims, batch: usize, rng: &mut Rng) -> OwnedBatch {
    let (d_obs, d_goal) = (dims.obs(), dims.goal());
    let obs: Vec<f32> = (0..batch * d_obs).map(|_| rng.normal_f32()).collect();
    let obs_next = obs.iter().map(|&o| o + 0.01 * rng.normal_f32()).collect();
    let mut pm1 = |_| if rng.bernoulli(0.5) { 1.0 } else { -1.0 };
    let g: Vec<f32> = (0..batch * d_goal).map(&mut pm1).collect();
    let ag: Vec<f32> = (0..batch * d_goal).map(&mut pm1).collect();
    let actions = (0..batch * DIM_ACT)
        .map(|_| rng.range_f32(-1.0, 1.0))
        .collect();
    let rewards = (0..batch)
        .map(|_| if rng.bernoulli(0.5) { -1.0 } else { 0.0 })
        .collect();
    OwnedBatch {
        obs,
        ag_next: ag.clone(),
        ag,
        g,
        obs_next,
        actions,
        rewards,
        batch,
    }
}

/// SAC updates per second of `arch` (batch 256, 5 blocks, one thread), timed over at least
/// `seconds` after 3 warm-up updates. Like the peer, it cycles through 8 pre-made batches;
/// the policy noise is drawn inside the timed loop.
pub fn bench_sac_updates(arch: Arch, seconds: f64) -> f64 {
    bench_sac_updates_with(arch, Dims::default(), Pooling::Attention, seconds).updates_per_sec
}

/// What [`bench_sac_updates_with`] measured.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SacThroughput {
    pub updates_per_sec: f64,
    /// Floating-point operations of the matrix products of one update (`2 m n k` each).
    pub product_flops_per_update: f64,
}

/// [`bench_sac_updates`] for any network settings, with the products' work per update.
pub fn bench_sac_updates_with(
    arch: Arch,
    dims: Dims,
    pooling: Pooling,
    seconds: f64,
) -> SacThroughput {
    let batch = 256;
    let mut rng = Rng::new(1);
    let pool: Vec<OwnedBatch> = (0..8)
        .map(|_| random_batch(dims, batch, &mut rng))
        .collect();
    let mut sac = AnySac::with_pooling(arch, dims, pooling, SacConfig::default(), 0);
    let mut eps_next = vec![0.0f32; batch * DIM_ACT];
    let mut eps_pi = vec![0.0f32; batch * DIM_ACT];
    let mut step = |i: usize, sac: &mut AnySac, rng: &mut Rng| {
        for e in eps_next.iter_mut().chain(eps_pi.iter_mut()) {
            *e = rng.normal_f32();
        }
        sac.update(&pool[i % pool.len()].view(), &eps_next, &eps_pi);
    };
    for i in 0..3 {
        step(i, &mut sac, &mut rng);
    }
    let flops_before = crate::learn::nn::product_flops();
    let start = Instant::now();
    let mut done = 0usize;
    while done == 0 || start.elapsed().as_secs_f64() < seconds {
        step(done, &mut sac, &mut rng);
        done += 1;
    }
    let secs = start.elapsed().as_secs_f64();
    let flops = (crate::learn::nn::product_flops() - flops_before) as f64;
    SacThroughput {
        updates_per_sec: done as f64 / secs,
        product_flops_per_update: flops / done as f64,
    }
}

/// Deterministic actor forward passes of batch 1 per second (a rollout's cost per step), over
/// at least `seconds`, as the peer's `actor forward, batch 1`.
pub fn bench_actor_forward(arch: Arch, dims: Dims, pooling: Pooling, seconds: f64) -> f64 {
    let mut rng = Rng::new(2);
    let b = random_batch(dims, 16, &mut rng);
    let mut sac = AnySac::with_pooling(arch, dims, pooling, SacConfig::default(), 0);
    let (d_obs, d_goal) = (dims.obs(), dims.goal());
    let mut out = [0.0f32; DIM_ACT];
    let mut run = |i: usize, sac: &mut AnySac| {
        let r = i % b.batch;
        let x = GoalObs {
            obs: &b.obs[r * d_obs..(r + 1) * d_obs],
            ag: &b.ag[r * d_goal..(r + 1) * d_goal],
            g: &b.g[r * d_goal..(r + 1) * d_goal],
            batch: 1,
        };
        sac.act(&x, None, &mut out);
        std::hint::black_box(out);
    };
    for i in 0..10 {
        run(i, &mut sac);
    }
    let start = Instant::now();
    let mut done = 0usize;
    while done < 10 || start.elapsed().as_secs_f64() < seconds {
        run(done, &mut sac);
        done += 1;
    }
    done as f64 / start.elapsed().as_secs_f64()
}
