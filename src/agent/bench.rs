//! Throughput of SAC updates, measured the way the PyTorch peer measures its own.

use std::time::Instant;

use super::{AnySac, Arch, Batch, Dims, SacConfig, DIM_ACT};
use crate::rng::Rng;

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
    let dims = Dims::default();
    let batch = 256;
    let mut rng = Rng::new(1);
    let pool: Vec<OwnedBatch> = (0..8)
        .map(|_| random_batch(dims, batch, &mut rng))
        .collect();
    let mut sac = AnySac::new(arch, dims, SacConfig::default(), 0);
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
    let start = Instant::now();
    let mut done = 0usize;
    while done == 0 || start.elapsed().as_secs_f64() < seconds {
        step(done, &mut sac, &mut rng);
        done += 1;
    }
    done as f64 / start.elapsed().as_secs_f64()
}
