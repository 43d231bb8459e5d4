//! The learner on a problem small enough to learn in seconds: two point masses on a plane, each
//! moved by two of the four action values, each with its own continuous target. It runs the
//! real replay buffer, MC-HER relabelling (one "block" per point), normalisers and SAC, so a
//! failure here points at the learner, not at the manipulation world.

use crate::learn::agent::{AnySac, Arch, Dims, SacConfig, DIM_BODY, DIM_OBJ};
use crate::learn::train::buffer::{EpisodeShape, ReplayBuffer, StoredEpisode};
use crate::learn::train::learner::Learner;
use crate::sim::goals::{self, GoalKind, GoalLayout};
use crate::sim::rng::Rng;

/// Points live in [-HALF, HALF]^2.
const HALF: f32 = 0.3;
/// Displacement per unit of action and step.
const SPEED: f32 = 0.06;
const STEPS: usize = 20;
const N_POINTS: usize = 2;
const Z: f32 = 0.425;

struct PointMass {
    pos: [[f32; 2]; N_POINTS],
}

impl PointMass {
    fn reset(rng: &mut Rng) -> PointMass {
        PointMass {
            pos: [0; N_POINTS].map(|_| random_xy(rng)),
        }
    }

    fn step(&mut self, a: &[f32; 4]) {
        for (i, p) in self.pos.iter_mut().enumerate() {
            for d in 0..2 {
                p[d] = (p[d] + SPEED * a[2 * i + d].clamp(-1.0, 1.0)).clamp(-HALF, HALF);
            }
        }
    }

    /// The manipulation world's layout: 10 body values (unused here), then 15 per "block".
    fn observation(&self) -> Vec<f32> {
        let mut obs = vec![0.0; DIM_BODY + DIM_OBJ * N_POINTS];
        for (i, p) in self.pos.iter().enumerate() {
            let o = DIM_BODY + DIM_OBJ * i;
            obs[o..o + 3].copy_from_slice(&[p[0], p[1], Z]);
        }
        obs
    }

    fn achieved(&self) -> Vec<f32> {
        self.pos.iter().flat_map(|p| [p[0], p[1], Z]).collect()
    }
}

fn random_xy(rng: &mut Rng) -> [f32; 2] {
    [0; 2].map(|_| (rng.uniform_f64() as f32 * 2.0 - 1.0) * HALF)
}

fn random_goal(rng: &mut Rng) -> Vec<f32> {
    (0..N_POINTS)
        .flat_map(|_| {
            let [x, y] = random_xy(rng);
            [x, y, Z]
        })
        .collect()
}

/// One episode; returns it for the buffer and whether both points ended on target.
fn episode(learner: &mut Learner, rng: &mut Rng, noise: Option<&mut Rng>) -> (StoredEpisode, bool) {
    let layout = learner.layout;
    let mut world = PointMass::reset(rng);
    let goal = random_goal(rng);
    let mut e = StoredEpisode {
        obs: world.observation(),
        achieved: world.achieved(),
        actions: Vec::new(),
        goal: goal.clone(),
        steps: STEPS,
        class: 0,
    };
    let mut noise = noise;
    for _ in 0..STEPS {
        let eps: Option<Vec<f32>> = noise
            .as_deref_mut()
            .map(|r| (0..4).map(|_| r.normal_f32()).collect());
        let a = learner.act(
            &world.observation(),
            &world.achieved(),
            &goal,
            eps.as_deref(),
        );
        world.step(&a);
        e.actions.extend_from_slice(&a);
        e.obs.extend(world.observation());
        e.achieved.extend(world.achieved());
    }
    let success = goals::success(GoalKind::Continuous, layout, &world.achieved(), &goal);
    (e, success)
}

/// Trains for `cycles` cycles (4 episodes, 16 updates of batch 128 each) and returns the
/// deterministic success rate on `eval` fresh episodes.
fn train_and_evaluate(arch: Arch, seed: u64, cycles: usize, eval: usize) -> f64 {
    let layout = GoalLayout::new(N_POINTS).unwrap();
    let dims = Dims::continuous(N_POINTS);
    let sac = AnySac::new(arch, dims, SacConfig::default(), seed);
    let mut learner = Learner::new(sac, GoalKind::Continuous, layout, dims.obs());
    let shape = EpisodeShape {
        obs_len: dims.obs(),
        goal_len: dims.goal(),
        action_len: 4,
        steps: STEPS,
    };
    let mut buffer = ReplayBuffer::new(shape, 2000);
    let mut env_rng = Rng::derive(seed, "env", 0);
    let mut noise_rng = Rng::derive(seed, "noise", 0);
    let mut batch_rng = Rng::derive(seed, "batches", 0);
    let mut buffer_rng = Rng::derive(seed, "buffer", 0);
    for _ in 0..cycles {
        for _ in 0..4 {
            let (e, _) = episode(&mut learner, &mut env_rng, Some(&mut noise_rng));
            learner.observe(&e.obs, &e.achieved);
            buffer.store(e, &mut buffer_rng).unwrap();
        }
        learner.recompute();
        for _ in 0..16 {
            learner.gradients(&buffer, 128, 0.8, None, &mut batch_rng, &mut noise_rng);
            learner.sac.step();
        }
    }
    let mut eval_rng = Rng::derive(seed, "eval", 0);
    let successes = (0..eval)
        .filter(|_| episode(&mut learner, &mut eval_rng, None).1)
        .count();
    successes as f64 / eval as f64
}

#[test]
fn sac_with_mc_her_learns_to_reach_two_targets() {
    // Untrained, the policy reaches both targets by chance only.
    let untrained = train_and_evaluate(Arch::Flat, 0, 0, 100);
    assert!(untrained < 0.2, "untrained success rate {untrained}");
    let t = std::time::Instant::now();
    let rate = train_and_evaluate(Arch::Flat, 0, 150, 100);
    eprintln!(
        "point mass, flat: {rate:.2} success after {:.1} s",
        t.elapsed().as_secs_f64()
    );
    assert!(rate > 0.9, "success rate {rate} after training");
}
