//! The training loop, read top to bottom:
//!
//! for each epoch, for each cycle:
//!   1. every worker runs `episodes_per_cycle` episodes in its own thread with the
//!      stochastic policy: semantic goals drawn uniformly from the discovered ones (from a
//!      stack of 2 with probability `semantic_stacked_reset_p`, 0 in the paper); continuous
//!      goals of a class drawn by learning progress, from the biased reset with probability
//!      `biased_reset_p`. With `cycle_reset = "continue"` (the paper's) a worker draws one
//!      goal and one reset per cycle and each later episode continues from where the previous
//!      one ended (unless a block fell, or a continuous goal was reached); with "fresh" every
//!      episode has its own goal and reset. With probability `self_eval_p`
//!      (continuous goals) the cycle is a self-evaluation instead: uniform classes,
//!      deterministic policy, unbiased reset, outcomes to the curriculum, and (with
//!      `self_eval_trained`, the original's) stored and trained on like the others;
//!   2. in worker order, an episode that touches a held-out goal is dropped whole; otherwise it
//!      is stored in its worker's buffer, feeds the normalisers and (semantic) adds its final
//!      configuration to the discovered goals;
//!   3. `updates_per_cycle` synchronous updates: every worker computes the SAC gradients of an
//!      MC-HER batch from its own buffer, the gradients are summed in worker order (over
//!      every process's workers, as one chain: [`Collective::ordered_fold_f32`]), one Adam
//!      step, the parameters copied to every worker;
//!
//! then every `eval_every_epochs`: `eval_goals_per_class` goals of every evaluation class with
//! the deterministic policy from fresh unbiased resets, every one written to the trace in full,
//! and the epoch's metrics with the curriculum state.
//!
//! Determinism: each worker has its own random streams derived from (run seed, worker index);
//! everything that crosses workers is combined in worker order, never in completion order.
//! With several processes (MPI ranks), workers, episode ids and random streams are numbered
//! over the whole run and rank 0 writes the trace, so P processes of W workers give the run
//! of one process of P x W workers.

use std::io::{Seek, Write};
use std::time::Instant;

use crate::learn::agent::{part_ranges, split_parts, AnySac, Combine, UpdateStats};
use crate::learn::nn::matmul_kernel;
use crate::learn::train::buffer::{EpisodeShape, ReplayBuffer, StoredEpisode};
use crate::learn::train::collective::{Collective, SingleProcess};
use crate::learn::train::config::CycleReset;
use crate::learn::train::config::TrainConfig;
use crate::learn::train::curriculum::{min_outcomes_for_workers, Curriculum, WINDOW};
use crate::learn::train::discovery::{touches_held_out, DiscoveredGoals};
use crate::learn::train::her::{relabelled_goals, ReplayClasses};
use crate::learn::train::learner::Learner;
use crate::learn::train::normalizer::Normalizer;
use crate::sim::goals::{self, lifted_stacked, GoalKind, GoalLayout, LiftedStacked};
use crate::sim::rng::Rng;
use crate::sim::world::{
    is_fallen, ResetKind, World, WorldConfig, ACTION_LEN, BLOCK_OBS_LEN, BODY_OBS_LEN,
};
use crate::trace::rollout::{
    achieved_goal, run_episode_in, run_header, EpisodeSpec, RecordSink, Recorded,
};
use crate::trace::{pb, TraceError, TraceWriter};

/// What one epoch measured.
#[derive(Clone, Debug, PartialEq)]
pub struct EpochReport {
    pub epoch: u32,
    /// (class, last-step success rate) of the evaluation, if one ran.
    pub class_rates: Vec<(String, f32)>,
    pub global_success_rate: Option<f32>,
    pub critic_loss: f32,
    pub policy_loss: f32,
    /// Entropy weight after the epoch.
    pub alpha: f32,
    /// The epoch's update signals (`None` when it made no update).
    pub signals: Option<UpdateSignals>,
    /// Environment steps of the epoch's cycles (training episodes and self-evaluations;
    /// evaluation episodes not counted) and updates made.
    pub env_steps: u64,
    pub updates: u64,
    pub train_episodes: u64,
    /// Training episodes (self-evaluations not counted) that ended with a block below the
    /// table top.
    pub off_table_episodes: u64,
    /// Training episodes with a block lifted, and with a block on another, at some step
    /// ([`crate::sim::goals::lifted_stacked`] of each step's observed block positions).
    pub lifted_episodes: u64,
    pub stacked_episodes: u64,
    /// Episodes in the replay buffers of all the run's workers after the epoch.
    pub buffer_episodes: u64,
    pub self_eval_episodes: u64,
    pub held_out_dropped: u64,
    pub discovered_goals: usize,
    /// Continuous goals: (class, learning progress, competence, training probability).
    pub curriculum: Vec<(String, f64, f64, f64)>,
    pub env_steps_per_sec: f64,
    pub updates_per_sec: f64,
    /// Wall seconds of the epoch's cycles spent collecting (rollouts, storage, trace records)
    /// and updating; the rest of the epoch is its evaluation.
    pub collect_secs: f64,
    pub update_secs: f64,
}

#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error("{0}")]
    Trace(#[from] TraceError),
    #[error("{0}")]
    World(#[from] crate::sim::world::WorldError),
    #[error("{0}")]
    Goal(#[from] crate::sim::goals::GoalError),
    #[error("{0}")]
    Config(#[from] crate::learn::train::config::ConfigError),
    #[error("a worker thread panicked")]
    WorkerPanicked,
    #[error("rank {rank}: {reason}")]
    Collective { rank: usize, reason: String },
}

/// One worker: a replica of the networks (identical parameters; its own workspace), its
/// replay buffer and its random streams.
pub struct Worker {
    pub learner: Learner,
    pub buffer: ReplayBuffer,
    pub goal_rng: Rng,
    pub noise_rng: Rng,
    pub batch_rng: Rng,
    pub buffer_rng: Rng,
    /// Within a cycle of continued episodes: where the last one ended. Always `None` between
    /// cycles (so never in a checkpoint).
    carried: Option<CarriedWorld>,
}

/// The world a training episode ended in, for the next episode of its cycle to continue from.
struct CarriedWorld {
    world: World,
    /// Whether that episode succeeded at its last step.
    success: bool,
    /// The seed of the reset that began the chain of episodes.
    chain_reset_seed: u64,
}

/// Whether an episode may continue from where the previous one of its cycle ended (the
/// paper's cycle): not if a block fell below the table top, nor, for continuous goals, after a
/// success.
fn may_continue(kind: GoalKind, carried: &CarriedWorld) -> bool {
    let fallen = carried.world.block_positions().into_iter().any(is_fallen);
    !fallen && !(kind == GoalKind::Continuous && carried.success)
}

/// The random streams of worker `w`: named, derived from the run seed. Worker 0's are the
/// single-worker run's.
const WORKER_STREAMS: [&str; 4] = ["goals", "noise", "batches", "buffer"];

/// An episode to run: by which worker, how, and whether it goes to the trace.
#[derive(Clone, Debug)]
struct Job {
    worker: usize,
    spec: EpisodeSpec,
    deterministic: bool,
    /// Probability of a uniform random action at each step instead of the policy's sample
    /// (training episodes only).
    random_action_p: f64,
    /// Override the finger command with "close" (`fingers_closed`).
    fingers_closed: bool,
    traced: bool,
    /// The curriculum class (continuous goals), else 0.
    class: usize,
    /// Keep the world this episode ends in for the next one of the cycle to continue from.
    keep_world: bool,
}

/// Keeps an episode's records in memory; the world hash only when it will be traced.
struct KeepSink {
    hash: bool,
    kept: Recorded,
}

impl RecordSink for KeepSink {
    fn needs_world_hash(&self) -> bool {
        self.hash
    }
    fn start(&mut self, s: &pb::EpisodeStart) {
        self.kept.start(s);
    }
    fn step(&mut self, s: &pb::Step) {
        self.kept.step(s);
    }
    fn end(&mut self, e: &pb::EpisodeEnd) {
        self.kept.end(e);
    }
}

impl Worker {
    fn rollout(
        &mut self,
        world: &WorldConfig,
        kind: GoalKind,
        layout: GoalLayout,
        job: &Job,
    ) -> Result<Recorded, TrainError> {
        let goal = job.spec.desired_goal.clone();
        let mut sink = KeepSink {
            hash: job.traced,
            kept: Recorded::default(),
        };
        let (learner, noise) = (&mut self.learner, &mut self.noise_rng);
        let deterministic = job.deterministic;
        let random_p = job.random_action_p;
        let mut policy = |w: &World| {
            let obs = w.observation();
            let ag = achieved_goal(kind, layout, &w.block_positions());
            if deterministic {
                learner.act(&obs, &ag, &goal, None)
            } else if random_p > 0.0 && noise.bernoulli(random_p) {
                // Uniform exploration (the original HER code's random_eps); no draw at all
                // when the probability is 0, so such runs keep their streams.
                std::array::from_fn(|_| noise.range_f32(-1.0, 1.0))
            } else {
                let eps: [f32; ACTION_LEN] = std::array::from_fn(|_| noise.normal_f32());
                learner.act(&obs, &ag, &goal, Some(&eps))
            }
        };
        let fingers_closed = job.fingers_closed;
        let mut policy = |w: &World| {
            let mut a = policy(w);
            if fingers_closed {
                // As Fetch's Push: the fingers stay shut whatever the policy's fourth output.
                a[3] = -1.0;
            }
            a
        };
        // A continued episode starts where the previous one of its cycle ended, if it may;
        // otherwise (or when there is none) from its own fresh reset.
        let mut spec = job.spec.clone();
        let carried = self.carried.take();
        let (mut state, chain_reset_seed) = match carried {
            Some(c) if spec.continues.is_some() && may_continue(kind, &c) => {
                spec.reset_seed = c.chain_reset_seed;
                (c.world, c.chain_reset_seed)
            }
            _ => {
                spec.continues = None;
                let fresh = World::new(world, spec.reset_kind, spec.reset_seed)?;
                (fresh, spec.reset_seed)
            }
        };
        let outcome = run_episode_in(&mut state, &spec, &mut policy, &mut sink)?;
        if job.keep_world {
            self.carried = Some(CarriedWorld {
                world: state,
                success: outcome.success_last_step,
                chain_reset_seed,
            });
        }
        Ok(sink.kept)
    }
}

/// The learner and everything it keeps between cycles.
pub struct Trainer {
    pub config: TrainConfig,
    pub world: WorldConfig,
    pub layout: GoalLayout,
    pub kind: GoalKind,
    pub seed: u64,
    pub workers: Vec<Worker>,
    /// The run's normaliser statistics (every worker's episodes); workers hold copies.
    pub obs_norm: Normalizer,
    pub goal_norm: Option<Normalizer>,
    pub discovered: DiscoveredGoals,
    pub curriculum: Curriculum,
    /// Decides which cycles are self-evaluations.
    pub cycle_rng: Rng,
    pub collective: Box<dyn Collective>,
    pub episodes_started: u64,
    pub held_out_dropped: u64,
    /// Epochs completed (the next epoch to run).
    pub epochs_done: u32,
    /// With several workers in one process, whether the step after each update's gradients
    /// runs on every worker's thread ([`sum_and_step_in_parallel`]) or on this one; the bytes
    /// are the same either way (only `bench train --serial-step` and the tests turn it off).
    pub parallel_step: bool,
    /// Wall seconds of the updates so far, split in their two phases; shown by `bench train`,
    /// never written to a trace.
    pub update_timing: UpdateTiming,
}

/// Where an update's wall time goes: the workers' gradient computations (one batch each, in
/// parallel) and the step after them (the gradients summed, Adam, the replicas' copies).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct UpdateTiming {
    pub gradient_secs: f64,
    pub step_secs: f64,
}

impl Trainer {
    pub fn new(config: TrainConfig, seed: u64) -> Result<Trainer, TrainError> {
        Trainer::with_collective(config, seed, Box::new(SingleProcess))
    }

    pub fn with_collective(
        config: TrainConfig,
        seed: u64,
        collective: Box<dyn Collective>,
    ) -> Result<Trainer, TrainError> {
        config.validate("config")?;
        let world = WorldConfig {
            n_blocks: config.n_blocks,
            hand_command: config.hand_command,
            ..WorldConfig::default()
        };
        world.validate()?;
        let layout = GoalLayout::new(config.n_blocks)?;
        let kind = config.goal_kind;
        let arch = config.arch;
        let pooling = config.pooling;
        let sac_config = config.sac_config();
        let dims = config.dims();
        let shape = EpisodeShape {
            obs_len: world.obs_len(),
            goal_len: layout.goal_len(kind),
            action_len: ACTION_LEN,
            steps: config.episode_steps as usize,
        };
        // Every worker of every process starts from the same parameters: the networks' seed
        // (the paper's MPI workers broadcast rank 0's; here each builds the same ones).
        let net_seed = Rng::derive_seed(seed, "networks", 0);
        let rank = collective.rank();
        let mut workers: Vec<Worker> = (0..config.workers)
            .map(|w| {
                let stream = (rank * config.workers + w) as u64;
                let sac = AnySac::with_pooling(arch, dims, pooling, sac_config, net_seed);
                Worker {
                    learner: Learner::new(sac, kind, layout, world.obs_len()),
                    buffer: ReplayBuffer::new(shape, config.buffer_episodes),
                    goal_rng: Rng::derive(seed, WORKER_STREAMS[0], stream),
                    noise_rng: Rng::derive(seed, WORKER_STREAMS[1], stream),
                    batch_rng: Rng::derive(seed, WORKER_STREAMS[2], stream),
                    buffer_rng: Rng::derive(seed, WORKER_STREAMS[3], stream),
                    carried: None,
                }
            })
            .collect();
        let n_classes = goals::continuous_class_count(layout);
        Ok(Trainer {
            obs_norm: Normalizer::new(world.obs_len()),
            goal_norm: (kind == GoalKind::Continuous)
                .then(|| Normalizer::new(layout.goal_len(kind))),
            discovered: DiscoveredGoals::new(),
            curriculum: {
                // The minimum count scales with every worker of the run, all processes
                // included (docs/curriculum.md#minimum-count).
                let min = match config.curriculum_min_outcomes {
                    0 => min_outcomes_for_workers(config.workers * collective.size()),
                    n => n,
                };
                let c = Curriculum::with_window(n_classes, WINDOW, min);
                if config.lp_per_epoch {
                    c.per_epoch()
                } else {
                    c
                }
            },
            cycle_rng: Rng::derive(seed, "cycles", 0),
            collective,
            parallel_step: true,
            update_timing: UpdateTiming::default(),
            episodes_started: 0,
            held_out_dropped: 0,
            epochs_done: 0,
            workers: {
                sync_replicas(&mut workers);
                workers
            },
            layout,
            kind,
            world,
            config,
            seed,
        })
    }

    /// The seeds a trace header records: the run seed and every named stream (worker streams
    /// with their index).
    pub fn seeds(&self) -> Vec<pb::NamedSeed> {
        let mut seeds = vec![pb::NamedSeed {
            name: "run".into(),
            seed: self.seed,
        }];
        for name in ["networks", "cycles", "reset", "eval-goals", "goal-norm"] {
            seeds.push(pb::NamedSeed {
                name: name.to_string(),
                seed: Rng::derive_seed(self.seed, name, 0),
            });
        }
        // Every worker of the run, all processes included (rank 0 writes the header).
        for stream in 0..self.total_workers() as u64 {
            for name in WORKER_STREAMS {
                seeds.push(pb::NamedSeed {
                    name: format!("{name}/{stream}"),
                    seed: Rng::derive_seed(self.seed, name, stream),
                });
            }
        }
        seeds
    }

    pub fn header(&self, command: &str) -> pb::RunHeader {
        let config_json = serde_json::to_string(&self.config).expect("config serialises");
        let mut h = run_header(
            &self.world,
            self.kind,
            self.seed,
            self.seeds(),
            config_json,
            command,
        );
        h.matmul_kernel = matmul_kernel();
        h.processes = Some(self.collective.size() as u32);
        h.workers_per_process = Some(self.workers.len() as u32);
        h.mpi_library = self.collective.library_version();
        h
    }

    /// Workers of the whole run: every process's.
    pub fn total_workers(&self) -> usize {
        self.workers.len() * self.collective.size()
    }

    /// The run-wide index of this process's first worker.
    pub fn first_worker(&self) -> usize {
        self.collective.rank() * self.workers.len()
    }

    /// Whether this process writes the trace, the metrics and the checkpoint (rank 0).
    pub fn is_root(&self) -> bool {
        self.collective.rank() == 0
    }

    /// The networks of worker 0 (every replica holds the same parameters).
    pub fn sac(&self) -> &AnySac {
        &self.workers[0].learner.sac
    }

    fn next_spec(
        &mut self,
        phase: pb::Phase,
        class: String,
        goal: Vec<f32>,
        epoch: u32,
        reset_kind: ResetKind,
    ) -> EpisodeSpec {
        let episode_id = self.episodes_started;
        self.episodes_started += 1;
        EpisodeSpec {
            episode_id,
            phase,
            goal_kind: self.kind,
            goal_class: class,
            desired_goal: goal,
            reset_kind,
            reset_seed: Rng::derive_seed(self.seed, "reset", episode_id),
            continues: None,
            policy: format!(
                "sac:{}:{}",
                self.config.arch,
                if phase == pb::Phase::Train {
                    "stochastic"
                } else {
                    "deterministic"
                }
            ),
            epoch,
            steps: self.config.episode_steps,
        }
    }

    /// A training goal for worker `w`: (class index, class name, goal, reset).
    fn training_goal(&mut self, w: usize, self_eval: bool) -> (usize, String, Vec<f32>, ResetKind) {
        let layout = self.layout;
        let rng = &mut self.workers[w].goal_rng;
        match self.kind {
            GoalKind::Semantic => {
                let goal = self.discovered.sample(layout, rng);
                let class = goals::classify_semantic(layout, &goal)
                    .map(|c| c.name().to_string())
                    .unwrap_or_default();
                // Drawn only when the setting is on, so that runs without it draw the goals
                // they always drew (validation keeps n_blocks >= 2 for semantic goals).
                let p = self.config.semantic_stacked_reset_p;
                let reset = if p > 0.0 && rng.bernoulli(p) {
                    ResetKind::Stacked { height: 2 }
                } else {
                    ResetKind::Semantic
                };
                (0, class, goal, reset)
            }
            GoalKind::Continuous => {
                let n_classes = self.curriculum.n_classes();
                let k = if self_eval || !self.config.curriculum {
                    rng.index(n_classes)
                } else {
                    self.curriculum.sample_class(rng)
                };
                let [gx, gy, _] = self.world.gripper_start_m;
                let base_draw = goals::BaseDraw::from_setting(self.config.base_clear_of_gripper);
                let mut goal =
                    goals::sample_continuous_goal_with(layout, k, [gx, gy], base_draw, rng);
                goals::lift_air_target(&mut goal, self.config.air_target_p, rng);
                let max_height = layout.n_blocks.min(5);
                // A stack needs two blocks: one block never draws (the draws of n >= 2 stand).
                let reset =
                    if !self_eval && max_height >= 2 && rng.bernoulli(self.config.biased_reset_p) {
                        ResetKind::Stacked {
                            height: 2 + rng.index(max_height - 1),
                        }
                    } else if !self_eval && base_draw.redraws(layout.n_blocks) {
                        // The original's table reset is a no-stack goal draw: its base (block
                        // 0) is kept clear of the gripper as a goal's is. Self-evaluation
                        // resets stay unbiased.
                        ResetKind::SemanticClearOfStart
                    } else {
                        ResetKind::Semantic
                    };
                let name = goals::continuous_class_name(k).unwrap_or("").to_string();
                (k, name, goal, reset)
            }
        }
    }

    /// Runs `jobs`, each on its worker; worker threads run in parallel, each through its own
    /// jobs in order. The records come back in job order.
    fn run_jobs(&mut self, jobs: &[Job]) -> Result<Vec<Recorded>, TrainError> {
        let (world, kind, layout) = (&self.world, self.kind, self.layout);
        let mut out: Vec<Option<Recorded>> = vec![None; jobs.len()];
        if self.workers.len() == 1 {
            for (slot, job) in out.iter_mut().zip(jobs) {
                *slot = Some(self.workers[0].rollout(world, kind, layout, job)?);
            }
        } else {
            let results = std::thread::scope(|s| {
                let handles: Vec<_> = self
                    .workers
                    .iter_mut()
                    .enumerate()
                    .map(|(w, worker)| {
                        s.spawn(move || {
                            jobs.iter()
                                .enumerate()
                                .filter(|(_, j)| j.worker == w)
                                .map(|(i, j)| Ok((i, worker.rollout(world, kind, layout, j)?)))
                                .collect::<Result<Vec<_>, TrainError>>()
                        })
                    })
                    .collect();
                handles
                    .into_iter()
                    .map(|h| h.join().map_err(|_| TrainError::WorkerPanicked)?)
                    .collect::<Result<Vec<_>, TrainError>>()
            })?;
            for (i, rec) in results.into_iter().flatten() {
                out[i] = Some(rec);
            }
        }
        Ok(out.into_iter().map(|r| r.expect("every job ran")).collect())
    }

    /// Step 3 of a cycle: one synchronous update of every worker's replica, and what its
    /// batches said (`None` when no worker of the run had data).
    fn update(&mut self) -> Option<UpdateSignals> {
        let n = self.config.batch_size;
        let p = self.config.her_future_p;
        let class_p = (self.kind == GoalKind::Continuous && self.config.curriculum)
            .then(|| self.curriculum.replay_probabilities());
        let absent_uniform = self.config.replay_absent_class_uniform;
        let class_p = class_p
            .as_deref()
            .map(|p| ReplayClasses { p, absent_uniform });
        let grad_one = |w: &mut Worker| {
            (!w.buffer.is_empty()).then(|| {
                w.learner
                    .gradients(&w.buffer, n, p, class_p, &mut w.batch_rng, &mut w.noise_rng)
            })
        };
        let gradients_started = Instant::now();
        let stats: Vec<Option<UpdateStats>> = if self.workers.len() == 1 {
            vec![grad_one(&mut self.workers[0])]
        } else {
            std::thread::scope(|s| {
                let handles: Vec<_> = self
                    .workers
                    .iter_mut()
                    .map(|w| s.spawn(move || grad_one(w)))
                    .collect();
                handles
                    .into_iter()
                    .map(|h| h.join().expect("a gradient thread panicked"))
                    .collect()
            })
        };
        self.update_timing.gradient_secs += gradients_started.elapsed().as_secs_f64();
        let step_started = Instant::now();
        let result = if self.collective.size() > 1 {
            self.sum_and_step_across_processes(&stats)
        } else if stats.iter().all(Option::is_none) {
            None
        } else {
            if self.parallel_step && self.workers.len() > 1 {
                sum_and_step_in_parallel(&mut self.workers, &stats);
            } else {
                self.sum_and_step(&stats);
            }
            // Sums from -0.0 (the identity of addition), as the chain across processes.
            let (acc, with_data) = UpdateStats::combine(&stats);
            Some(UpdateStats::finish(acc, with_data as f32))
        };
        self.update_timing.step_secs += step_started.elapsed().as_secs_f64();
        result.map(|stats| {
            // The gradient the step took (the lead holds the sum over the run's workers).
            let (ga, gc) = self.workers[0].learner.sac.grads_mut();
            UpdateSignals {
                stats,
                actor_grad_norm: l2_norm(ga),
                critic_grad_norm: l2_norm(gc),
            }
        })
    }

    /// The gradients of every worker summed into worker 0's, one step of worker 0 and its
    /// parameters copied to the other workers (one process).
    fn sum_and_step(&mut self, stats: &[Option<UpdateStats>]) {
        // The easy-to-get-wrong part: the sum is over workers in index order, and a worker
        // without data contributes zeros (its buffers may hold a stale gradient).
        let (first, rest) = self.workers.split_at_mut(1);
        let lead = &mut first[0].learner.sac;
        if stats[0].is_none() {
            let (ga, gc) = lead.grads_mut();
            ga.fill(0.0);
            gc.fill(0.0);
            *lead.alpha_grad_mut() = 0.0;
        }
        for (w, st) in rest.iter_mut().zip(&stats[1..]) {
            if st.is_none() {
                continue;
            }
            let alpha_grad = *w.learner.sac.alpha_grad_mut();
            let (wa, wc) = w.learner.sac.grads_mut();
            let (ga, gc) = lead.grads_mut();
            for (g, &v) in ga.iter_mut().zip(wa.iter()) {
                *g += v;
            }
            for (g, &v) in gc.iter_mut().zip(wc.iter()) {
                *g += v;
            }
            *lead.alpha_grad_mut() += alpha_grad;
        }
        lead.step();
        sync_replicas(&mut self.workers);
    }

    /// [`Trainer::sum_and_step`] over every process's workers: the same sum in the same
    /// order, worker by worker of the run, as one chain ([`Collective::ordered_fold_f32`])
    /// that also carries the entropy weight's gradient, how many workers had data and their
    /// losses. Every process then takes the same step. `None` when no worker of the run had
    /// data (no step, as in one process).
    fn sum_and_step_across_processes(
        &mut self,
        stats: &[Option<UpdateStats>],
    ) -> Option<UpdateStats> {
        let (na, nc) = {
            let (ga, gc) = self.workers[0].learner.sac.grads_mut();
            (ga.len(), gc.len())
        };
        // [actor gradients | critic gradients | alpha gradient, workers with data,
        //  the update stats (sums, or extremes: UpdateStats::COMBINE)]
        let tail = na + nc;
        let mut acc = vec![-0.0f32; tail + 2 + UpdateStats::LEN];
        let starts_the_run = self.collective.rank() == 0;
        let workers = &mut self.workers;
        self.collective
            .ordered_fold_f32(&mut acc, FOLD_PIECE_LEN, &mut |offset, piece| {
                for (w, (worker, st)) in workers.iter_mut().zip(stats).enumerate() {
                    let first_of_run = starts_the_run && w == 0;
                    let sac = &mut worker.learner.sac;
                    let mut scalars = [0.0f32; 2 + UpdateStats::LEN];
                    match st {
                        Some(s) => {
                            scalars[..2].copy_from_slice(&[*sac.alpha_grad_mut(), 1.0]);
                            scalars[2..].copy_from_slice(&s.to_array());
                        }
                        None => scalars[2..].copy_from_slice(&UpdateStats::identity_array()),
                    }
                    let (ga, gc) = sac.grads_mut();
                    let parts: [(usize, &[f32]); 3] = [(0, ga), (na, gc), (tail, &scalars)];
                    for (start, values) in parts {
                        // This part's overlap with the piece.
                        let lo = start.max(offset);
                        let hi = (start + values.len()).min(offset + piece.len());
                        if lo >= hi {
                            continue;
                        }
                        let (dst, src) = (
                            &mut piece[lo - offset..hi - offset],
                            &values[lo - start..hi - start],
                        );
                        if first_of_run {
                            // Worker 0 of the run sets the sum (zeros without data), as the
                            // lead's own gradients are the sum's start in one process.
                            if st.is_some() || start == tail {
                                dst.copy_from_slice(src);
                            } else {
                                dst.fill(0.0);
                            }
                        } else if st.is_some() && start == tail {
                            // The scalars: sums, then each stat as it combines.
                            for (i, (d, &v)) in dst.iter_mut().zip(src).enumerate() {
                                let k = lo - tail + i;
                                *d = match k.checked_sub(2) {
                                    None => *d + v,
                                    Some(f) => UpdateStats::COMBINE[f].fold(*d, v),
                                };
                            }
                        } else if st.is_some() {
                            for (d, &v) in dst.iter_mut().zip(src) {
                                *d += v;
                            }
                        }
                    }
                }
            });
        let with_data = acc[tail + 1];
        if with_data == 0.0 {
            return None;
        }
        let lead = &mut self.workers[0].learner.sac;
        {
            let (ga, gc) = lead.grads_mut();
            ga.copy_from_slice(&acc[..na]);
            gc.copy_from_slice(&acc[na..tail]);
        }
        *lead.alpha_grad_mut() = acc[tail];
        lead.step();
        sync_replicas(&mut self.workers);
        let stats: [f32; UpdateStats::LEN] = acc[tail + 2..].try_into().expect("the stats");
        Some(UpdateStats::finish(stats, with_data))
    }

    /// Makes every worker's replica match worker 0's parameters and the run's normalisers
    /// (after loading a checkpoint).
    pub fn sync_workers(&mut self) {
        sync_replicas(&mut self.workers);
        self.share_normalizers();
    }

    /// Copies the run's normaliser statistics into every worker.
    fn share_normalizers(&mut self) {
        for w in &mut self.workers {
            w.learner.obs_norm = self.obs_norm.clone();
            w.learner.goal_norm = self.goal_norm.clone();
        }
    }

    /// One cycle: rollouts, storage, updates.
    fn cycle<O: EpochOut>(
        &mut self,
        epoch: u32,
        out: &mut O,
        acc: &mut EpochAccumulator,
    ) -> Result<(), TrainError> {
        let t0 = Instant::now();
        let self_eval = self.kind == GoalKind::Continuous
            && self.config.curriculum
            && self.cycle_rng.bernoulli(self.config.self_eval_p);
        let phase = if self_eval {
            pb::Phase::SelfEval
        } else {
            pb::Phase::Train
        };
        let every = u64::from(self.config.trace_train_every);
        let random_action_p = if self_eval {
            0.0
        } else {
            self.config.random_action_p
        };
        let continued = self.config.cycle_reset == CycleReset::Continue && !self_eval;
        let epc = self.config.episodes_per_cycle;
        let (first, local) = (self.first_worker(), self.workers.len());
        let mut jobs = Vec::new();
        for g in 0..self.total_workers() {
            // Episode ids run over every worker of the run in order; another process's
            // workers take theirs there.
            if !(first..first + local).contains(&g) {
                self.episodes_started += u64::from(epc);
                continue;
            }
            let w = g - first;
            if continued {
                // The paper's cycle: one goal and one reset per worker, each later episode
                // continuing from the previous one's end (the worker decides at run time
                // whether it may). A traced cycle is traced whole, so its continued episodes
                // replay from the trace.
                let (class, name, goal, reset) = self.training_goal(w, false);
                let mut previous = None;
                let mut traced = false;
                for e in 0..epc {
                    let mut spec = self.next_spec(phase, name.clone(), goal.clone(), epoch, reset);
                    if e == 0 {
                        // One cycle in `every`, by its first episode id: about one training
                        // episode in `every`, as with fresh cycles.
                        let epc = u64::from(epc.max(1));
                        traced = every > 0 && (spec.episode_id / epc) % every == 0;
                    }
                    spec.continues = previous;
                    previous = Some(spec.episode_id);
                    jobs.push(Job {
                        worker: w,
                        spec,
                        deterministic: false,
                        random_action_p,
                        fingers_closed: self.config.fingers_closed,
                        traced,
                        class,
                        keep_world: e + 1 < epc,
                    });
                }
                continue;
            }
            for _ in 0..epc {
                let (class, name, goal, reset) = self.training_goal(w, self_eval);
                let spec = self.next_spec(phase, name, goal, epoch, reset);
                let traced = every > 0 && spec.episode_id % every == 0;
                jobs.push(Job {
                    worker: w,
                    spec,
                    deterministic: self_eval,
                    random_action_p,
                    fingers_closed: self.config.fingers_closed,
                    traced,
                    class,
                    keep_world: false,
                });
            }
        }
        let records = self.run_jobs(&jobs)?;
        let (gl, ol) = (self.layout.goal_len(self.kind), self.world.obs_len());
        // This process's episodes, in job order (its workers' order): what is traced, what
        // feeds the curriculum, what is kept for the buffers and the normalisers.
        let mut traced = Vec::new();
        let mut outcomes: Vec<f32> = Vec::new();
        let mut counts = CycleCounts::default();
        let mut kept: Vec<KeptEpisode> = Vec::new();
        for (job, rec) in jobs.iter().zip(records) {
            counts.env_steps += rec.steps.len() as u64;
            let trained = !self_eval || self.config.self_eval_trained;
            let stored = trained.then(|| to_stored(&rec, &job.spec.desired_goal, job.class));
            if self_eval {
                let success = rec.end.as_ref().is_some_and(|e| e.success_last_step);
                outcomes.extend([job.class as f32, if success { 1.0 } else { 0.0 }]);
                counts.self_eval_episodes += 1;
            } else {
                counts.train_episodes += 1;
                counts.off_table_episodes += u64::from(ended_off_table(&rec));
                let held = lifted_stacked_at_some_step(&rec);
                counts.lifted_episodes += u64::from(held.lifted);
                counts.stacked_episodes += u64::from(held.stacked);
            }
            if job.traced {
                traced.push(rec);
            }
            // Self-evaluations: the original also stores and trains on them; otherwise they
            // only feed the curriculum.
            let Some(stored) = stored else {
                continue;
            };
            // Held-out goals never reach the learner: not the buffer, not the normalisers,
            // not goal discovery (the last step included).
            if touches_held_out(
                self.config.scenario,
                self.layout,
                stored.achieved.chunks_exact(gl),
            ) {
                counts.held_out_dropped += 1;
                continue;
            }
            let goal_rows = match &self.goal_norm {
                // Semantic goals go in raw: no goal normaliser.
                None => None,
                // The original feeds the goal normaliser the desired goals the learner will
                // see: each transition's goal relabelled as MC-HER does (its own stream, so
                // no other draw moves).
                Some(_) if self.config.goal_norm_relabelled => {
                    let mut rng = Rng::derive(self.seed, "goal-norm", job.spec.episode_id);
                    Some(relabelled_goals(
                        &stored,
                        self.kind,
                        self.layout,
                        self.config.her_future_p,
                        &mut rng,
                    ))
                }
                // Else the achieved goals themselves (`None`: read from `stored`).
                Some(_) => None,
            };
            kept.push(KeptEpisode {
                worker: job.worker,
                stored,
                goal_rows,
            });
        }
        // Across processes, in the run's worker order: the normalisers' sums and the counts
        // (one chain), discovered goals, self-evaluation outcomes, the traced episodes.
        let (obs_sums, goal_sums, totals) = {
            let (n_obs, n_goal) = (
                2 * ol + 1,
                self.goal_norm.as_ref().map_or(0, |_| 2 * gl + 1),
            );
            let mut all = vec![0.0f64; n_obs + n_goal + CycleCounts::LEN];
            self.collective.ordered_fold_f64(&mut all, &mut |all| {
                let (obs, rest) = all.split_at_mut(n_obs);
                let (goal, count) = rest.split_at_mut(n_goal);
                let mut obs_delta = Normalizer::from_sums(ol, obs);
                for k in &kept {
                    obs_delta.update(&k.stored.obs);
                }
                obs.copy_from_slice(&obs_delta.sums());
                if n_goal > 0 {
                    let mut goal_delta = Normalizer::from_sums(gl, goal);
                    for k in &kept {
                        goal_delta.update(k.goal_rows.as_ref().unwrap_or(&k.stored.achieved));
                    }
                    goal.copy_from_slice(&goal_delta.sums());
                }
                counts.add_to(count);
            });
            let count = CycleCounts::from_sums(&all[n_obs + n_goal..]);
            all.truncate(n_obs + n_goal);
            let goal = all.split_off(n_obs);
            (all, goal, count)
        };
        self.obs_norm.add_sums(&obs_sums);
        self.obs_norm.recompute();
        if let Some(g) = self.goal_norm.as_mut() {
            g.add_sums(&goal_sums);
            g.recompute();
        }
        self.share_normalizers();
        let new_goals: Vec<f32> = if self.kind == GoalKind::Semantic {
            kept.iter()
                .flat_map(|k| k.stored.achieved_at(k.stored.steps, gl).to_vec())
                .collect()
        } else {
            Vec::new()
        };
        for goal in self.collective.all_gather_f32(&new_goals).chunks_exact(gl) {
            self.discovered.add(goal);
        }
        for pair in self.collective.all_gather_f32(&outcomes).chunks_exact(2) {
            self.curriculum.record(pair[0] as usize, pair[1] > 0.5);
        }
        if let Some(all) = self.gather_records(traced)? {
            for rec in all.iter().flatten() {
                out.episode(rec)?;
            }
        }
        acc.env_steps += totals.env_steps;
        acc.train_episodes += totals.train_episodes;
        acc.off_table_episodes += totals.off_table_episodes;
        acc.lifted_episodes += totals.lifted_episodes;
        acc.stacked_episodes += totals.stacked_episodes;
        acc.self_eval_episodes += totals.self_eval_episodes;
        self.held_out_dropped += totals.held_out_dropped;
        for k in kept {
            let worker = &mut self.workers[k.worker];
            worker
                .buffer
                .store(k.stored, &mut worker.buffer_rng)
                .expect("shapes follow the config");
        }
        acc.env_secs += t0.elapsed().as_secs_f64();
        let t1 = Instant::now();
        for _ in 0..self.config.updates_per_cycle {
            if let Some(signals) = self.update() {
                acc.signals.add(&signals);
                acc.updates += 1;
            }
        }
        acc.update_secs += t1.elapsed().as_secs_f64();
        Ok(())
    }

    /// Every process's `local` records on rank 0, in rank order (`None` elsewhere). One
    /// process passes them through; several send them encoded.
    fn gather_records(
        &mut self,
        local: Vec<Recorded>,
    ) -> Result<Option<Vec<Vec<Recorded>>>, TrainError> {
        if self.collective.size() == 1 {
            return Ok(Some(vec![local]));
        }
        let Some(all) = self.collective.gather_bytes(encode_records(&local)) else {
            return Ok(None);
        };
        all.iter()
            .enumerate()
            .map(|(rank, bytes)| {
                decode_records(bytes).map_err(|reason| TrainError::Collective {
                    rank,
                    reason: format!("its episode records do not decode: {reason}"),
                })
            })
            .collect::<Result<Vec<_>, _>>()
            .map(Some)
    }

    /// The evaluation: every class's goals, deterministic, unbiased resets, all traced.
    fn evaluate<O: EpochOut>(
        &mut self,
        epoch: u32,
        out: &mut O,
    ) -> Result<Vec<(String, f32)>, TrainError> {
        let per_class = self.config.eval_goals_per_class;
        let mut classes: Vec<(usize, String, Vec<Vec<f32>>)> = Vec::new();
        match self.kind {
            GoalKind::Semantic => {
                for class in goals::classes_for(self.config.n_blocks) {
                    let mut rng = Rng::derive(
                        self.seed,
                        "eval-goals",
                        u64::from(epoch) * 64 + class.index() as u64,
                    );
                    let g = goals::sample_class(self.layout, class, &mut rng, per_class);
                    classes.push((class.index(), class.name().to_string(), g));
                }
            }
            GoalKind::Continuous => {
                let [gx, gy, _] = self.world.gripper_start_m;
                let base_draw = goals::BaseDraw::from_setting(self.config.base_clear_of_gripper);
                for k in goals::continuous_classes_for(self.config.n_blocks) {
                    let mut rng =
                        Rng::derive(self.seed, "eval-goals", u64::from(epoch) * 64 + k as u64);
                    let mut g = goals::sample_continuous_class_with(
                        self.layout,
                        k,
                        [gx, gy],
                        base_draw,
                        &mut rng,
                        per_class,
                    );
                    // After the class's draws, so that a run without air targets keeps them.
                    for goal in &mut g {
                        goals::lift_air_target(goal, self.config.air_target_p, &mut rng);
                    }
                    let name = goals::continuous_class_name(k).unwrap_or("").to_string();
                    classes.push((k, name, g));
                }
            }
        }
        // Episode i runs on worker i mod (the run's workers); each process runs its own
        // workers' share. Replicas are identical and the policy deterministic, so which
        // worker runs an evaluation episode changes none of its bytes.
        let (first, local, total) = (
            self.first_worker(),
            self.workers.len(),
            self.total_workers(),
        );
        let mut owners = Vec::new();
        let mut jobs = Vec::new();
        for (k, name, goals_) in &classes {
            for goal in goals_ {
                let spec = self.next_spec(
                    pb::Phase::Eval,
                    name.clone(),
                    goal.clone(),
                    epoch,
                    ResetKind::Semantic,
                );
                let g = owners.len() % total;
                owners.push(g / local);
                if !(first..first + local).contains(&g) {
                    continue;
                }
                jobs.push(Job {
                    worker: g - first,
                    spec,
                    deterministic: true,
                    random_action_p: 0.0,
                    fingers_closed: self.config.fingers_closed,
                    traced: true,
                    class: *k,
                    keep_world: false,
                });
            }
        }
        let records = self.run_jobs(&jobs)?;
        // Every process learns every episode's outcome; rank 0 gets the records to write.
        let local_successes: Vec<f32> = records
            .iter()
            .map(|r| r.end.as_ref().is_some_and(|e| e.success_last_step) as u8 as f32)
            .collect();
        let all_successes = self.collective.all_gather_f32(&local_successes);
        let mut rest = all_successes.as_slice();
        let successes_per_rank: Vec<Vec<f32>> = (0..self.collective.size())
            .map(|r| {
                let (mine, after) = rest.split_at(owners.iter().filter(|&&o| o == r).count());
                rest = after;
                mine.to_vec()
            })
            .collect();
        let successes: Vec<bool> = in_job_order(successes_per_rank, &owners)
            .expect("the gather holds every rank's outcomes")
            .into_iter()
            .map(|v| v > 0.5)
            .collect();
        if let Some(all) = self.gather_records(records)? {
            let in_order = in_job_order(all, &owners).map_err(|rank| TrainError::Collective {
                rank,
                reason: "it sent fewer evaluation episodes than it ran".into(),
            })?;
            for rec in &in_order {
                out.episode(rec)?;
            }
        }
        let mut rates = Vec::new();
        let mut i = 0;
        for (_, name, goals_) in &classes {
            let mut n_success = 0usize;
            for _ in goals_ {
                n_success += successes[i] as usize;
                i += 1;
            }
            rates.push((name.clone(), n_success as f32 / per_class.max(1) as f32));
        }
        Ok(rates)
    }

    /// One training epoch and its evaluation; `on_cycle` is told each finished cycle.
    pub fn epoch<O: EpochOut>(
        &mut self,
        epoch: u32,
        out: &mut O,
        mut on_cycle: impl FnMut(u32),
    ) -> Result<EpochReport, TrainError> {
        let mut acc = EpochAccumulator::default();
        for cycle in 0..self.config.cycles_per_epoch {
            self.cycle(epoch, out, &mut acc)?;
            on_cycle(cycle + 1);
        }
        // Per-epoch learning progress (the original's): the probabilities the next epoch
        // draws with. A no-op when they are recomputed at every draw.
        self.curriculum.refresh();
        let evaluate =
            self.config.eval_every_epochs > 0 && (epoch + 1) % self.config.eval_every_epochs == 0;
        let class_rates = if evaluate {
            self.evaluate(epoch, out)?
        } else {
            Vec::new()
        };
        let global = (!class_rates.is_empty())
            .then(|| class_rates.iter().map(|(_, r)| r).sum::<f32>() / class_rates.len() as f32);
        let buffer_episodes = {
            let mut sum = [0.0f64];
            let workers = &self.workers;
            self.collective.ordered_fold_f64(&mut sum, &mut |sum| {
                sum[0] += workers.iter().map(|w| w.buffer.len() as f64).sum::<f64>();
            });
            sum[0] as u64
        };
        let curriculum = if self.kind == GoalKind::Continuous {
            let p = self.curriculum.probabilities();
            (0..self.curriculum.n_classes())
                .map(|k| {
                    (
                        goals::continuous_class_name(k).unwrap_or("").to_string(),
                        self.curriculum.learning_progress(k),
                        self.curriculum.competence(k),
                        p[k],
                    )
                })
                .collect()
        } else {
            Vec::new()
        };
        let report = EpochReport {
            epoch,
            global_success_rate: global,
            critic_loss: (acc.signals.stats[0] / acc.updates.max(1) as f64) as f32,
            policy_loss: (acc.signals.stats[1] / acc.updates.max(1) as f64) as f32,
            signals: acc.signals.finish(acc.updates),
            env_steps: acc.env_steps,
            updates: acc.updates,
            off_table_episodes: acc.off_table_episodes,
            lifted_episodes: acc.lifted_episodes,
            stacked_episodes: acc.stacked_episodes,
            buffer_episodes,
            alpha: self.sac().alpha(),
            train_episodes: acc.train_episodes,
            self_eval_episodes: acc.self_eval_episodes,
            held_out_dropped: self.held_out_dropped,
            discovered_goals: self.discovered.len(),
            curriculum,
            env_steps_per_sec: acc.env_steps as f64 / acc.env_secs.max(1e-9),
            updates_per_sec: acc.updates as f64 / acc.update_secs.max(1e-9),
            collect_secs: acc.env_secs,
            update_secs: acc.update_secs,
            class_rates,
        };
        out.metrics(&metrics_record(&report, self.config.eval_goals_per_class))?;
        out.flush()?;
        self.epochs_done = epoch + 1;
        Ok(report)
    }
}

/// Sums over the cycles of an epoch.
#[derive(Default)]
struct EpochAccumulator {
    env_steps: u64,
    env_secs: f64,
    update_secs: f64,
    updates: u64,
    signals: SignalAccumulator,
    train_episodes: u64,
    off_table_episodes: u64,
    lifted_episodes: u64,
    stacked_episodes: u64,
    self_eval_episodes: u64,
}

/// One update's signals: its combined [`UpdateStats`] and the norms of the gradient its step
/// took.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UpdateSignals {
    pub stats: UpdateStats,
    /// L2 norms of the summed gradient over the run's workers, as the optimiser took it.
    pub actor_grad_norm: f32,
    pub critic_grad_norm: f32,
}

/// The updates of an epoch: sums (in f64, update order) of the fields that average and the
/// extremes of those that do not.
#[derive(Clone, Debug)]
struct SignalAccumulator {
    stats: [f64; UpdateStats::LEN],
    extremes: [f32; UpdateStats::LEN],
    grad_norms: [f64; 2],
}

impl Default for SignalAccumulator {
    fn default() -> SignalAccumulator {
        SignalAccumulator {
            stats: [0.0; UpdateStats::LEN],
            extremes: UpdateStats::identity_array(),
            grad_norms: [0.0; 2],
        }
    }
}

impl SignalAccumulator {
    fn add(&mut self, u: &UpdateSignals) {
        for (i, v) in u.stats.to_array().into_iter().enumerate() {
            match UpdateStats::COMBINE[i] {
                Combine::Mean => self.stats[i] += f64::from(v),
                c => self.extremes[i] = c.fold(self.extremes[i], v),
            }
        }
        self.grad_norms[0] += f64::from(u.actor_grad_norm);
        self.grad_norms[1] += f64::from(u.critic_grad_norm);
    }

    /// The epoch's signals over `updates` updates (`None` without any).
    fn finish(&self, updates: u64) -> Option<UpdateSignals> {
        if updates == 0 {
            return None;
        }
        let k = updates as f64;
        let mut a = [0.0f32; UpdateStats::LEN];
        for (i, v) in a.iter_mut().enumerate() {
            *v = match UpdateStats::COMBINE[i] {
                Combine::Mean => (self.stats[i] / k) as f32,
                _ => self.extremes[i],
            };
        }
        Some(UpdateSignals {
            stats: UpdateStats::from_array(a),
            actor_grad_norm: (self.grad_norms[0] / k) as f32,
            critic_grad_norm: (self.grad_norms[1] / k) as f32,
        })
    }
}

/// The L2 norm of `v`, summed in f64 in four fixed lanes (the same bytes whatever the threads).
pub fn l2_norm(v: &[f32]) -> f32 {
    let mut lanes = [0.0f64; 4];
    let chunks = v.chunks_exact(4);
    let rest = chunks.remainder();
    for c in chunks {
        for (l, &x) in lanes.iter_mut().zip(c) {
            *l += f64::from(x) * f64::from(x);
        }
    }
    for (l, &x) in lanes.iter_mut().zip(rest) {
        *l += f64::from(x) * f64::from(x);
    }
    ((lanes[0] + lanes[1]) + (lanes[2] + lanes[3])).sqrt() as f32
}

/// [`Trainer::sum_and_step`] in one process, on one thread per worker: the parameters are cut
/// into as many ranges as there are workers and thread k sums range k of every worker's
/// gradients (in worker order, as the serial sum), steps it (`StepPart::apply`) and copies
/// it to every replica. Every value goes through the same operations in the same order as in
/// the serial path, so the bytes are the same; only the entropy weight's step (one number) and
/// the counters stay on this thread.
fn sum_and_step_in_parallel(workers: &mut [Worker], stats: &[Option<UpdateStats>]) {
    let n = workers.len();
    let has_data: Vec<bool> = stats.iter().map(Option::is_some).collect();
    let (first, rest) = workers.split_at_mut(1);
    let lead = &mut first[0].learner.sac;
    let mut alpha_grad = if has_data[0] {
        *lead.alpha_grad_mut()
    } else {
        0.0
    };
    for (w, _) in rest.iter_mut().zip(&has_data[1..]).filter(|(_, &d)| d) {
        alpha_grad += *w.learner.sac.alpha_grad_mut();
    }
    *lead.alpha_grad_mut() = alpha_grad;
    // Each replica's gradients (to read) and parameters (to write), cut as the lead's.
    struct ReplicaPart<'a> {
        has_data: bool,
        grads: (&'a [f32], &'a [f32]),
        params: (&'a mut [f32], &'a mut [f32], &'a mut [f32]),
    }
    let mut replica_parts: Vec<std::vec::IntoIter<ReplicaPart<'_>>> = Vec::new();
    for (w, &d) in rest.iter_mut().zip(&has_data[1..]) {
        let ((ga, gc), (pa, pc, pt)) = w.learner.sac.grads_and_params_mut();
        let (ar, cr) = (part_ranges(ga.len(), n), part_ranges(gc.len(), n));
        let parts: Vec<ReplicaPart<'_>> = split_parts(pa, &ar)
            .into_iter()
            .zip(split_parts(pc, &cr))
            .zip(split_parts(pt, &cr))
            .zip(ar.iter().zip(&cr))
            .map(|(((pa, pc), pt), (ra, rc))| ReplicaPart {
                has_data: d,
                grads: (&ga[ra.clone()], &gc[rc.clone()]),
                params: (pa, pc, pt),
            })
            .collect();
        replica_parts.push(parts.into_iter());
    }
    let lead_has_data = has_data[0];
    {
        let lead_parts = lead.step_parts(n);
        std::thread::scope(|s| {
            let handles: Vec<_> = lead_parts
                .into_iter()
                .map(|mut part| {
                    let mut replicas: Vec<ReplicaPart<'_>> = replica_parts
                        .iter_mut()
                        .map(|r| r.next().expect("one part per worker"))
                        .collect();
                    s.spawn(move || {
                        let (ga, gc) = part.grads_mut();
                        if !lead_has_data {
                            ga.fill(0.0);
                            gc.fill(0.0);
                        }
                        for r in replicas.iter().filter(|r| r.has_data) {
                            for (g, &v) in ga.iter_mut().zip(r.grads.0) {
                                *g += v;
                            }
                            for (g, &v) in gc.iter_mut().zip(r.grads.1) {
                                *g += v;
                            }
                        }
                        part.apply();
                        let (a, c, t) = part.params();
                        for r in &mut replicas {
                            r.params.0.copy_from_slice(a);
                            r.params.1.copy_from_slice(c);
                            r.params.2.copy_from_slice(t);
                        }
                    })
                })
                .collect();
            for h in handles {
                h.join().expect("a step thread panicked");
            }
        });
    }
    let (log_alpha, updates) = lead.scalars();
    for w in rest {
        w.learner.sac.set_scalars(log_alpha, updates);
    }
}

/// Copies worker 0's parameters and entropy weight into every other worker.
fn sync_replicas(workers: &mut [Worker]) {
    let (first, rest) = workers.split_at_mut(1);
    let lead = &first[0].learner.sac;
    let (a, c, t) = lead.params();
    let (log_alpha, updates) = lead.scalars();
    for w in rest {
        let (wa, wc, wt) = w.learner.sac.params_mut();
        wa.copy_from_slice(a);
        wc.copy_from_slice(c);
        wt.copy_from_slice(t);
        w.learner.sac.set_scalars(log_alpha, updates);
    }
}

/// Where an epoch's records go: the trace on rank 0 ([`TraceWriter`]), nowhere on the other
/// ranks ([`NotWritten`]), which send theirs to rank 0.
pub trait EpochOut {
    fn episode(&mut self, rec: &Recorded) -> Result<(), TrainError>;
    fn metrics(&mut self, m: &pb::EpochMetrics) -> Result<(), TrainError>;
    fn flush(&mut self) -> Result<(), TrainError>;
}

impl<W: Write + Seek> EpochOut for TraceWriter<W> {
    fn episode(&mut self, rec: &Recorded) -> Result<(), TrainError> {
        self.start_episode(rec.start.as_ref().expect("a rollout starts"))?;
        for s in &rec.steps {
            self.step(s)?;
        }
        self.end_episode(rec.end.as_ref().expect("a rollout ends"))?;
        Ok(())
    }
    fn metrics(&mut self, m: &pb::EpochMetrics) -> Result<(), TrainError> {
        Ok(self.write_metrics(m)?)
    }
    fn flush(&mut self) -> Result<(), TrainError> {
        Ok(TraceWriter::flush(self)?)
    }
}

/// The records of a rank other than 0: not written here.
pub struct NotWritten;

impl EpochOut for NotWritten {
    fn episode(&mut self, _rec: &Recorded) -> Result<(), TrainError> {
        Ok(())
    }
    fn metrics(&mut self, _m: &pb::EpochMetrics) -> Result<(), TrainError> {
        Ok(())
    }
    fn flush(&mut self) -> Result<(), TrainError> {
        Ok(())
    }
}

/// Values per piece of the gradient chain across processes: 256 KiB, so that the next rank
/// adds the first piece while this one sends the second.
const FOLD_PIECE_LEN: usize = 1 << 16;

/// An episode kept for a worker's buffer, with the rows it adds to the goal normaliser when
/// they are not its achieved goals (the relabelled goals).
struct KeptEpisode {
    worker: usize,
    stored: StoredEpisode,
    goal_rows: Option<Vec<f32>>,
}

/// Items that each rank sent in its own job order (`per_rank[r]`), back in the run's job
/// order (`owners[i]`: the rank that ran job i); `Err(rank)` if that rank sent too few.
fn in_job_order<T>(per_rank: Vec<Vec<T>>, owners: &[usize]) -> Result<Vec<T>, usize> {
    let mut sent: Vec<std::vec::IntoIter<T>> = per_rank.into_iter().map(Vec::into_iter).collect();
    owners
        .iter()
        .map(|&o| sent.get_mut(o).and_then(Iterator::next).ok_or(o))
        .collect()
}

/// A cycle's counts, summed over processes in the normalisers' chain (exact: integers far
/// below 2^53).
#[derive(Clone, Copy, Debug, Default)]
struct CycleCounts {
    env_steps: u64,
    train_episodes: u64,
    self_eval_episodes: u64,
    held_out_dropped: u64,
    off_table_episodes: u64,
    lifted_episodes: u64,
    stacked_episodes: u64,
}

impl CycleCounts {
    const LEN: usize = 7;

    fn add_to(&self, sums: &mut [f64]) {
        let mine = [
            self.env_steps,
            self.train_episodes,
            self.self_eval_episodes,
            self.held_out_dropped,
            self.off_table_episodes,
            self.lifted_episodes,
            self.stacked_episodes,
        ];
        for (s, v) in sums.iter_mut().zip(mine) {
            *s += v as f64;
        }
    }

    fn from_sums(sums: &[f64]) -> CycleCounts {
        CycleCounts {
            env_steps: sums[0] as u64,
            train_episodes: sums[1] as u64,
            self_eval_episodes: sums[2] as u64,
            held_out_dropped: sums[3] as u64,
            off_table_episodes: sums[4] as u64,
            lifted_episodes: sums[5] as u64,
            stacked_episodes: sums[6] as u64,
        }
    }
}

/// Whether some step's observation has a block lifted, and has a block on another (the start
/// state not counted, as the report counts the steps of a replayed episode).
fn lifted_stacked_at_some_step(rec: &Recorded) -> LiftedStacked {
    let mut held = LiftedStacked::default();
    let mut positions = Vec::new();
    for step in &rec.steps {
        positions.clear();
        positions.extend(block_positions(&step.observation));
        let state = lifted_stacked(&positions);
        held.lifted |= state.lifted;
        held.stacked |= state.stacked;
        if held.lifted && held.stacked {
            break;
        }
    }
    held
}

/// Whether the episode's last observation has a block's centre below the table top.
fn ended_off_table(rec: &Recorded) -> bool {
    let last = match rec.steps.last() {
        Some(s) => &s.observation,
        None => match &rec.start {
            Some(s) => &s.initial_observation,
            None => return false,
        },
    };
    block_positions(last).any(is_fallen)
}

/// The blocks' centres (x, y, z in metres, world frame) in an observation: the first three
/// numbers of each block's part after the body's.
fn block_positions(observation: &[f32]) -> impl Iterator<Item = [f32; 3]> + '_ {
    observation
        .get(BODY_OBS_LEN..)
        .unwrap_or_default()
        .chunks_exact(BLOCK_OBS_LEN)
        .map(|b| [b[0], b[1], b[2]])
}

/// Episode records as bytes, for another process: per record its start, step count, steps
/// and end, each length-delimited protobuf.
fn encode_records(records: &[Recorded]) -> Vec<u8> {
    use prost::Message as _;
    let mut out = Vec::new();
    out.extend_from_slice(&(records.len() as u64).to_le_bytes());
    for r in records {
        let start = r.start.as_ref().expect("a rollout starts");
        let end = r.end.as_ref().expect("a rollout ends");
        start
            .encode_length_delimited(&mut out)
            .expect("a Vec grows");
        out.extend_from_slice(&(r.steps.len() as u64).to_le_bytes());
        for s in &r.steps {
            s.encode_length_delimited(&mut out).expect("a Vec grows");
        }
        end.encode_length_delimited(&mut out).expect("a Vec grows");
    }
    out
}

/// The inverse of [`encode_records`].
fn decode_records(mut bytes: &[u8]) -> Result<Vec<Recorded>, String> {
    use prost::Message as _;
    fn count(bytes: &mut &[u8]) -> Result<usize, String> {
        if bytes.len() < 8 {
            return Err("cut short".into());
        }
        let (n, rest) = bytes.split_at(8);
        *bytes = rest;
        Ok(u64::from_le_bytes(n.try_into().expect("8 bytes")) as usize)
    }
    let n = count(&mut bytes)?;
    let mut out = Vec::new();
    for _ in 0..n {
        let start =
            pb::EpisodeStart::decode_length_delimited(&mut bytes).map_err(|e| e.to_string())?;
        let n_steps = count(&mut bytes)?;
        // Pushed one by one: a count never sizes an allocation.
        let mut steps = Vec::new();
        for _ in 0..n_steps {
            steps.push(pb::Step::decode_length_delimited(&mut bytes).map_err(|e| e.to_string())?);
        }
        let end = pb::EpisodeEnd::decode_length_delimited(&mut bytes).map_err(|e| e.to_string())?;
        out.push(Recorded {
            start: Some(start),
            steps,
            end: Some(end),
        });
    }
    if !bytes.is_empty() {
        return Err(format!("{} bytes after the last record", bytes.len()));
    }
    Ok(out)
}

/// The epoch's metrics record. Wall-clock throughput stays out of it (it is shown on the
/// progress bar): everything in a trace is a function of the seed.
pub(crate) fn metrics_record(r: &EpochReport, per_class: usize) -> pb::EpochMetrics {
    let metric = |name: &str, value: f64| pb::Metric {
        name: name.into(),
        value: Some(value),
    };
    pb::EpochMetrics {
        epoch: r.epoch,
        class_rates: r
            .class_rates
            .iter()
            .map(|(c, v)| pb::ClassRate {
                class_name: c.clone(),
                success_rate: Some(*v),
                n: per_class as u32,
            })
            .collect(),
        global_success_rate: r.global_success_rate,
        metrics: {
            let mut m = vec![
                metric("critic_loss", f64::from(r.critic_loss)),
                metric("policy_loss", f64::from(r.policy_loss)),
                metric("alpha", f64::from(r.alpha)),
                metric("train_episodes", r.train_episodes as f64),
                metric("self_eval_episodes", r.self_eval_episodes as f64),
                metric("held_out_dropped", r.held_out_dropped as f64),
                metric("discovered_goals", r.discovered_goals as f64),
            ];
            // The training signals (names in schemas/autotelic.proto, EpochMetrics).
            if let Some(u) = &r.signals {
                let st = &u.stats;
                for (name, v) in [
                    ("entropy", st.entropy),
                    ("q_mean", st.q_mean),
                    ("q_max", st.q_max),
                    ("q_above_bound_share", st.q_above_bound),
                    ("target_min", st.target_min),
                    ("target_max", st.target_max),
                    ("grad_norm/actor", u.actor_grad_norm),
                    ("grad_norm/critic", u.critic_grad_norm),
                    ("relabelled_share", st.relabelled_share),
                ] {
                    m.push(metric(name, f64::from(v)));
                }
            }
            m.push(metric("buffer_episodes", r.buffer_episodes as f64));
            let of_train = |n: u64| n as f64 / r.train_episodes.max(1) as f64;
            m.push(metric("off_table_share", of_train(r.off_table_episodes)));
            m.push(metric("lifted_share", of_train(r.lifted_episodes)));
            m.push(metric("stacked_share", of_train(r.stacked_episodes)));
            m.push(metric("env_steps", r.env_steps as f64));
            m.push(metric("updates", r.updates as f64));
            // The curriculum state: per class, learning progress, competence, probability.
            for (class, lp, competence, p) in &r.curriculum {
                m.push(metric(&format!("curriculum/lp/{class}"), *lp));
                m.push(metric(
                    &format!("curriculum/competence/{class}"),
                    *competence,
                ));
                m.push(metric(&format!("curriculum/p/{class}"), *p));
            }
            m
        },
    }
}

/// The buffer's view of a recorded episode.
fn to_stored(rec: &Recorded, goal: &[f32], class: usize) -> StoredEpisode {
    let start = rec.start.as_ref().expect("a rollout starts");
    let mut e = StoredEpisode {
        obs: start.initial_observation.clone(),
        achieved: start.initial_achieved_goal.clone(),
        actions: Vec::new(),
        goal: goal.to_vec(),
        steps: rec.steps.len(),
        class,
    };
    for s in &rec.steps {
        e.obs.extend_from_slice(&s.observation);
        e.achieved.extend_from_slice(&s.achieved_goal);
        e.actions.extend_from_slice(&s.action);
    }
    e
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::analysis::replay::{
        replay_episode, replay_episode_after, replay_in_order, world_config,
    };
    use crate::sim::goals::GoalKind;
    use crate::trace::read_trace;
    use crate::trace::rollout::CONTINUED;

    /// A run of seconds: 3 blocks, one epoch of 2 cycles of 2 updates, 20-step episodes.
    pub(crate) fn tiny(arch: &str) -> TrainConfig {
        TrainConfig {
            arch: arch.parse().expect("an architecture"),
            n_blocks: 3,
            epochs: 1,
            cycles_per_epoch: 2,
            updates_per_cycle: 2,
            batch_size: 16,
            episode_steps: 20,
            eval_goals_per_class: 1,
            trace_train_every: 2,
            ..TrainConfig::default()
        }
    }

    /// The trace of one epoch of `config` from `seed`.
    fn one_epoch_traced(config: TrainConfig, seed: u64) -> Vec<u8> {
        let mut trainer = Trainer::new(config, seed).unwrap();
        let mut writer = TraceWriter::new(std::io::Cursor::new(Vec::new())).unwrap();
        writer.write_header(&trainer.header("test")).unwrap();
        trainer.epoch(0, &mut writer, |_| {}).unwrap();
        writer.finish().unwrap().into_inner()
    }

    fn run(config: TrainConfig, seed: u64) -> Vec<u8> {
        let mut trainer = Trainer::new(config, seed).unwrap();
        let mut writer = TraceWriter::new(std::io::Cursor::new(Vec::new())).unwrap();
        writer.write_header(&trainer.header("test")).unwrap();
        let report = trainer.epoch(0, &mut writer, |_| {}).unwrap();
        let classes = match trainer.kind {
            GoalKind::Semantic => 6,
            GoalKind::Continuous => 3,
        };
        assert_eq!(
            report.class_rates.len(),
            classes,
            "3 blocks: six semantic evaluation classes, three continuous"
        );
        writer.finish().unwrap().into_inner()
    }

    #[test]
    fn one_seed_gives_one_run_and_its_episodes_replay() {
        for arch in ["flat", "rn", "gn"] {
            let a = run(tiny(arch), 5);
            assert_eq!(a, run(tiny(arch), 5), "{arch}: same seed, same bytes");
            let trace = read_trace(&a).unwrap();
            let config = world_config(&trace.header).unwrap();
            assert_eq!(trace.metrics.len(), 1);
            let evals = trace
                .episodes
                .iter()
                .filter(|e| e.start.phase == pb::Phase::Eval as i32)
                .count();
            assert_eq!(evals, 6);
            for v in replay_in_order(&config, &trace.episodes) {
                assert!(v.verified(), "{arch}: {:?}", v.divergence);
            }
        }
    }

    #[test]
    fn every_epoch_records_the_training_signals_within_their_ranges() {
        let config = TrainConfig {
            epochs: 2,
            ..tiny("rn")
        };
        let mut trainer = Trainer::new(config.clone(), 3).unwrap();
        let mut writer = TraceWriter::new(std::io::Cursor::new(Vec::new())).unwrap();
        writer.write_header(&trainer.header("test")).unwrap();
        for epoch in 0..2 {
            trainer.epoch(epoch, &mut writer, |_| {}).unwrap();
        }
        let trace = read_trace(&writer.finish().unwrap().into_inner()).unwrap();
        let bound = config.n_blocks as f64 / (1.0 - config.gamma);
        for m in &trace.metrics {
            let get = |name: &str| {
                m.metrics
                    .iter()
                    .find(|x| x.name == name)
                    .and_then(|x| x.value)
                    .unwrap_or_else(|| panic!("epoch {}: no {name}", m.epoch))
            };
            for name in [
                "critic_loss",
                "policy_loss",
                "alpha",
                "entropy",
                "q_mean",
                "q_max",
                "target_min",
                "target_max",
                "grad_norm/actor",
                "grad_norm/critic",
            ] {
                assert!(get(name).is_finite(), "{name}");
            }
            for share in ["q_above_bound_share", "relabelled_share", "off_table_share"] {
                assert!((0.0..=1.0).contains(&get(share)), "{share}: {}", get(share));
            }
            assert!(get("q_mean") <= get("q_max"));
            assert!(get("target_min") <= get("target_max"));
            assert!(get("grad_norm/actor") > 0.0 && get("grad_norm/critic") > 0.0);
            // MC-HER relabels each block's entries with probability 0.8 (16 x 3 draws).
            assert!((0.5..=1.0).contains(&get("relabelled_share")));
            // A fresh network sits far below the largest return.
            assert!(get("q_max") < bound, "q_max {} bound {bound}", get("q_max"));
            assert_eq!(get("updates"), f64::from(config.updates_per_cycle * 2));
            let train = get("train_episodes");
            assert_eq!(get("env_steps"), train * config.episode_steps as f64);
            // One worker: its buffer holds every training episode so far (below capacity).
            assert_eq!(
                get("buffer_episodes"),
                train * f64::from(m.epoch + 1),
                "epoch {}",
                m.epoch
            );
        }
    }

    #[test]
    fn the_l2_norm_sums_in_fixed_lanes() {
        assert_eq!(l2_norm(&[]), 0.0);
        assert_eq!(l2_norm(&[3.0, 4.0]), 5.0);
        assert_eq!(l2_norm(&[1.0; 9]), 3.0);
        let v: Vec<f32> = (0..1001).map(|i| (i as f32 * 0.37).sin()).collect();
        let serial = v.iter().map(|&x| f64::from(x).powi(2)).sum::<f64>().sqrt() as f32;
        assert!((l2_norm(&v) - serial).abs() <= 1e-6 * serial);
    }

    #[test]
    fn update_stats_combine_means_and_extremes_over_the_workers_with_data() {
        let s = |x: f32| UpdateStats::from_array([x, x, x, x, x, x / 10.0, x, x, 0.5]);
        let (acc, k) = UpdateStats::combine(&[Some(s(1.0)), None, Some(s(3.0))]);
        assert_eq!(k, 2);
        let done = UpdateStats::finish(acc, k as f32);
        assert_eq!(done.critic_loss, 2.0);
        assert_eq!(done.q_max, 3.0);
        assert_eq!(done.target_min, 1.0);
        assert_eq!(done.target_max, 3.0);
        assert_eq!(done.q_above_bound, 0.2);
        assert_eq!(done.relabelled_share, 0.5);
        // A NaN is never hidden by an extreme.
        let (acc, _) = UpdateStats::combine(&[Some(s(f32::NAN)), Some(s(1.0))]);
        assert!(UpdateStats::finish(acc, 2.0).q_max.is_nan());
    }

    /// The training episodes of a trace, in order.
    fn training(trace: &crate::trace::Trace) -> Vec<&crate::trace::Episode> {
        trace
            .episodes
            .iter()
            .filter(|e| e.start.phase == pb::Phase::Train as i32)
            .collect()
    }

    #[test]
    fn a_continued_cycle_starts_where_the_previous_episode_ended_and_replays() {
        for kind in [GoalKind::Semantic, GoalKind::Continuous] {
            let config = TrainConfig {
                goal_kind: kind,
                trace_train_every: 1,
                self_eval_p: 0.0,
                biased_reset_p: 0.0,
                ..tiny("flat")
            };
            assert_eq!(config.cycle_reset, CycleReset::Continue, "the default");
            let bytes = run(config, 4);
            let trace = read_trace(&bytes).unwrap();
            let world = world_config(&trace.header).unwrap();
            let train = training(&trace);
            assert_eq!(train.len(), 4, "{kind}: 2 cycles x 2 episodes, all traced");
            for pair in train.chunks_exact(2) {
                let (first, second) = (pair[0], pair[1]);
                assert_ne!(first.start.reset_kind, CONTINUED);
                let last = first.steps.last().unwrap();
                let ended = first.end.as_ref().unwrap();
                let fallen = replay_episode_with_positions(&world, first)
                    .into_iter()
                    .any(is_fallen);
                let may = !fallen && !(kind == GoalKind::Continuous && ended.success_last_step);
                // Same goal either way; the start is the first episode's end if it may.
                assert_eq!(second.start.desired_goal, first.start.desired_goal);
                if may {
                    assert_eq!(second.start.reset_kind, CONTINUED, "{kind}");
                    assert_eq!(second.start.continues_episode, Some(first.start.episode_id));
                    assert_eq!(second.start.reset_seed, first.start.reset_seed);
                    // The true first observation, not the reset's: the last one recorded.
                    assert_eq!(second.start.initial_observation, last.observation);
                    assert_eq!(
                        xxhash_rust::xxh3::xxh3_128(&second.start.initial_snapshot)
                            .to_be_bytes()
                            .to_vec(),
                        last.world_xxh3,
                        "{kind}: the second episode's snapshot is the first one's end state"
                    );
                } else {
                    assert_ne!(second.start.reset_kind, CONTINUED);
                }
            }
            assert!(
                train.iter().any(|e| e.start.reset_kind == CONTINUED),
                "{kind}: some cycle continued"
            );
            for v in replay_in_order(&world, &trace.episodes) {
                assert!(v.verified(), "{kind}: {:?}", v.divergence);
            }
        }
    }

    /// The block positions at the end of a replayed episode.
    fn replay_episode_with_positions(
        world: &WorldConfig,
        ep: &crate::trace::Episode,
    ) -> Vec<[f32; 3]> {
        replay_episode(world, ep).final_positions
    }

    #[test]
    fn a_one_worker_curriculum_counts_its_classes_within_five_epochs() {
        // docs/curriculum.md#minimum-count: the minimum scales with the workers, so with one
        // worker every class has a learning progress after a few epochs (the paper's 42 would
        // take about 20 here).
        let config = TrainConfig {
            goal_kind: GoalKind::Continuous,
            n_blocks: 2,
            cycles_per_epoch: 50,
            updates_per_cycle: 0,
            episode_steps: 2,
            eval_every_epochs: 0,
            trace_train_every: 0,
            ..tiny("flat")
        };
        let mut trainer = Trainer::new(config.clone(), 8).unwrap();
        assert_eq!(trainer.curriculum.min_outcomes(), 10);
        let mut writer = TraceWriter::new(std::io::Cursor::new(Vec::new())).unwrap();
        writer.write_header(&trainer.header("test")).unwrap();
        for epoch in 0..5 {
            trainer.epoch(epoch, &mut writer, |_| {}).unwrap();
        }
        for k in 0..trainer.curriculum.n_classes() {
            let n = trainer.curriculum.outcomes(k);
            assert!(n > 10, "class {k}: {n} outcomes after 5 epochs");
            assert!(
                n <= 42,
                "class {k}: {n} outcomes, so the paper's 42 would not count yet"
            );
        }
        // Self-evaluation episodes are trained on: the buffer holds them too.
        let stored = trainer.workers[0].buffer.stored_total();
        assert_eq!(
            stored,
            5 * 50 * 2,
            "every episode, self-evaluations included"
        );
        let paper = TrainConfig {
            curriculum_min_outcomes: 42,
            ..config
        };
        assert_eq!(
            Trainer::new(paper, 8).unwrap().curriculum.min_outcomes(),
            42
        );
    }

    #[test]
    fn fresh_cycles_give_every_episode_its_own_goal_and_reset() {
        let config = TrainConfig {
            cycle_reset: CycleReset::Fresh,
            trace_train_every: 1,
            ..tiny("flat")
        };
        let trace = read_trace(&run(config, 4)).unwrap();
        let train = training(&trace);
        assert_eq!(train.len(), 4);
        assert!(train
            .iter()
            .all(|e| e.start.reset_kind != CONTINUED && e.start.continues_episode.is_none()));
        let seeds: std::collections::BTreeSet<u64> =
            train.iter().map(|e| e.start.reset_seed).collect();
        assert_eq!(seeds.len(), 4, "a reset of its own for every episode");
    }

    /// A continued episode's snapshot is decoded only when it hashes to the replayed end of
    /// the episode it continues: without that episode's replay, or with any other snapshot
    /// (here a world of another configuration), the episode diverges at its start and its
    /// snapshot is never restored.
    #[test]
    fn a_continued_snapshot_is_restored_only_after_the_verified_end_it_hashes_to() {
        let config = TrainConfig {
            trace_train_every: 1,
            ..tiny("flat")
        };
        let trace = read_trace(&run(config, 4)).unwrap();
        let world = world_config(&trace.header).unwrap();
        let at = trace
            .episodes
            .iter()
            .position(|e| e.start.reset_kind == CONTINUED)
            .expect("a continued episode");
        let ep = trace.episodes[at].clone();
        let verdicts = replay_in_order(&world, &trace.episodes[..at]);
        let first = verdicts
            .iter()
            .find(|v| Some(v.episode_id) == ep.start.continues_episode)
            .expect("the episode it continues comes before it");
        let end = first.verified_end.expect("which verified");
        assert!(replay_episode_after(&world, &ep, Some(end)).verified());
        let start_quantity = |v: crate::analysis::replay::EpisodeVerdict| {
            let d = v.divergence.expect("diverges");
            assert_eq!((d.step, v.steps_verified), (None, 0));
            d.quantity
        };
        // Alone, or after another episode's end: not restored.
        assert_eq!(
            start_quantity(replay_episode(&world, &ep)),
            "continued episode's start"
        );
        let other_end = verdicts
            .iter()
            .find_map(|v| v.verified_end.filter(|e| e.episode_id != end.episode_id));
        if let Some(other_end) = other_end {
            assert_eq!(
                start_quantity(replay_episode_after(&world, &ep, Some(other_end))),
                "continued episode's start"
            );
        }
        // The snapshot of a world with another hand command, after the right episode: its hash
        // is not that episode's end.
        let mut other = ep.clone();
        other.start.initial_snapshot = World::new(
            &WorldConfig {
                hand_command: crate::sim::world::HandCommand::Accumulated,
                ..world.clone()
            },
            ResetKind::Semantic,
            1,
        )
        .unwrap()
        .snapshot();
        assert_eq!(
            start_quantity(replay_episode_after(&world, &other, Some(end))),
            "initial snapshot against the replayed end of the continued episode (hash)"
        );
        // Without the episode it continues named: refused too.
        let mut unnamed = ep.clone();
        unnamed.start.continues_episode = None;
        assert_eq!(
            start_quantity(replay_episode_after(&world, &unnamed, Some(end))),
            "continued episode"
        );
    }

    #[test]
    fn exploration_and_closed_fingers_show_in_the_recorded_actions_and_replay() {
        let plain = read_trace(&run(tiny("flat"), 3)).unwrap();
        let mut config = tiny("flat");
        config.trace_train_every = 1;
        config.random_action_p = 1.0;
        config.fingers_closed = true;
        let bytes = run(config, 3);
        let t = read_trace(&bytes).unwrap();
        let world = world_config(&t.header).unwrap();
        let train: Vec<&crate::trace::Episode> = t
            .episodes
            .iter()
            .filter(|e| e.start.phase == pb::Phase::Train as i32)
            .collect();
        assert!(!train.is_empty());
        for (ep, v) in t.episodes.iter().zip(replay_in_order(&world, &t.episodes)) {
            assert!(v.verified());
            // The finger command is "close" in every episode, evaluation included.
            assert!(ep.steps.iter().all(|s| s.action[3] == -1.0));
        }
        // With p = 1 every training action is uniform in [-1, 1], independent of the policy:
        // the first training episode's actions differ from the plain run's.
        for ep in &train {
            assert!(ep
                .steps
                .iter()
                .all(|s| s.action[..3].iter().all(|a| a.abs() <= 1.0)));
        }
        let plain_first = plain
            .episodes
            .iter()
            .find(|e| e.start.phase == pb::Phase::Train as i32)
            .unwrap();
        assert_ne!(plain_first.steps[0].action, train[0].steps[0].action);
    }

    #[test]
    fn every_training_episode_is_stored_or_dropped() {
        // The held-out filter itself is tested in `discovery`; here, its accounting.
        let mut config = tiny("flat");
        config.scenario = crate::sim::goals::TransferScenario::PyramidsAndStacks;
        let mut trainer = Trainer::new(config, 1).unwrap();
        let mut writer = TraceWriter::new(std::io::Cursor::new(Vec::new())).unwrap();
        writer.write_header(&trainer.header("test")).unwrap();
        let r = trainer.epoch(0, &mut writer, |_| {}).unwrap();
        assert_eq!(r.train_episodes, 4);
        assert_eq!(
            trainer.workers[0].buffer.len() as u64 + r.held_out_dropped,
            4
        );
    }

    /// The step on every worker's thread is the serial step, byte for byte: uneven parts
    /// (3 workers), the target averaged, IN's shared edge stage copied.
    #[test]
    fn the_parallel_step_gives_the_bytes_of_the_serial_one() {
        for arch in ["rn", "in", "flat"] {
            let config = TrainConfig {
                workers: 3,
                cycles_per_epoch: 3,
                updates_per_cycle: 3,
                ..tiny(arch)
            };
            let run_with = |parallel: bool| {
                let mut trainer = Trainer::new(config.clone(), 4).unwrap();
                trainer.parallel_step = parallel;
                let mut writer = TraceWriter::new(std::io::Cursor::new(Vec::new())).unwrap();
                writer.write_header(&trainer.header("test")).unwrap();
                trainer.epoch(0, &mut writer, |_| {}).unwrap();
                let bytes = writer.finish().unwrap().into_inner();
                let params: Vec<Vec<f32>> = trainer
                    .workers
                    .iter()
                    .flat_map(|w| {
                        let (a, c, t) = w.learner.sac.params();
                        [a.to_vec(), c.to_vec(), t.to_vec()]
                    })
                    .collect();
                (bytes, params, trainer.sac().scalars())
            };
            let (serial, parallel) = (run_with(false), run_with(true));
            assert!(
                serial == parallel,
                "{arch}: the parallel step changed the run"
            );
        }
    }

    /// One epoch of `config` on `ranks` thread ranks: rank 0's trace (decoded), and every
    /// rank's parameters and buffers.
    fn run_on_ranks(
        config: &TrainConfig,
        seed: u64,
        ranks: usize,
    ) -> (crate::trace::Trace, Vec<Vec<Vec<f32>>>) {
        let results = std::thread::scope(|s| {
            let handles: Vec<_> = crate::learn::train::collective::ThreadRanks::connected(ranks)
                .into_iter()
                .map(|t| {
                    s.spawn(move || {
                        let mut trainer =
                            Trainer::with_collective(config.clone(), seed, Box::new(t)).unwrap();
                        let mut writer =
                            TraceWriter::new(std::io::Cursor::new(Vec::new())).unwrap();
                        let root = trainer.is_root();
                        if root {
                            writer.write_header(&trainer.header("test")).unwrap();
                        }
                        for epoch in 0..config.epochs {
                            if root {
                                trainer.epoch(epoch, &mut writer, |_| {}).unwrap();
                            } else {
                                trainer.epoch(epoch, &mut NotWritten, |_| {}).unwrap();
                            }
                        }
                        let state: Vec<Vec<f32>> = trainer
                            .workers
                            .iter()
                            .flat_map(|w| {
                                let (a, c, t) = w.learner.sac.params();
                                let mut obs = Vec::new();
                                for i in 0..w.buffer.len() {
                                    obs.extend_from_slice(&w.buffer.episode(i).obs);
                                }
                                [a.to_vec(), c.to_vec(), t.to_vec(), obs]
                            })
                            .chain([trainer.obs_norm.sums().iter().map(|&x| x as f32).collect()])
                            .collect();
                        (root.then(|| writer.finish().unwrap().into_inner()), state)
                    })
                })
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().unwrap())
                .collect::<Vec<_>>()
        });
        let trace = read_trace(results[0].0.as_ref().unwrap()).unwrap();
        (trace, results.into_iter().map(|r| r.1).collect())
    }

    /// The contract of the MPI build, with threads for processes: P processes of W workers
    /// give the episodes, metrics and state of one process of P x W workers.
    #[test]
    fn processes_of_workers_give_the_run_of_one_process_with_all_of_them() {
        let semantic = TrainConfig {
            epochs: 2,
            trace_train_every: 1,
            ..tiny("rn")
        };
        let continuous = TrainConfig {
            goal_kind: GoalKind::Continuous,
            self_eval_p: 0.5,
            biased_reset_p: 0.5,
            cycles_per_epoch: 3,
            ..tiny("gn")
        };
        for (config, splits) in [
            // The one-process run last: the reference.
            (&semantic, [(2usize, 1usize), (1, 2)].as_slice()),
            (&semantic, &[(3, 1), (1, 3)]),
            (&continuous, &[(2, 2), (4, 1), (1, 4)]),
        ] {
            let mut runs = Vec::new();
            for &(ranks, workers) in splits {
                let c = TrainConfig {
                    workers,
                    ..config.clone()
                };
                runs.push(((ranks, workers), run_on_ranks(&c, 7, ranks)));
            }
            let ((_, one), (trace_one, state_one)) = runs.pop().unwrap();
            for ((ranks, workers), (trace, state)) in runs {
                let what = format!("{ranks} processes of {workers} against 1 of {one}");
                assert!(!trace.episodes.is_empty());
                assert!(trace.episodes == trace_one.episodes, "{what}: episodes");
                assert!(trace.metrics == trace_one.metrics, "{what}: metrics");
                assert_eq!(trace.header.seeds, trace_one.header.seeds, "{what}");
                assert_eq!(trace.header.processes, Some(ranks as u32));
                assert_eq!(trace.header.workers_per_process, Some(workers as u32));
                // Every worker's replica and buffer, and the normalisers, in the run's order
                // (each process's normaliser copy last).
                let flat: Vec<&Vec<f32>> = state.iter().flat_map(|s| &s[..s.len() - 1]).collect();
                let flat_one: Vec<&Vec<f32>> =
                    state_one.iter().flat_map(|s| &s[..s.len() - 1]).collect();
                assert!(flat == flat_one, "{what}: parameters and buffers");
                for s in &state {
                    assert!(s.last() == state_one[0].last(), "{what}: normalisers");
                }
            }
        }
    }

    #[test]
    fn two_workers_give_one_run_and_stay_in_sync() {
        let config = TrainConfig {
            workers: 2,
            ..tiny("rn")
        };
        let a = run(config.clone(), 3);
        assert_eq!(
            a,
            run(config.clone(), 3),
            "same seed, two workers, same bytes"
        );
        assert_ne!(a, run(tiny("rn"), 3), "one worker is another run");
        let trace = read_trace(&a).unwrap();
        let world = world_config(&trace.header).unwrap();
        for v in replay_in_order(&world, &trace.episodes) {
            assert!(v.verified());
        }
        let mut trainer = Trainer::new(config, 3).unwrap();
        let mut writer = TraceWriter::new(std::io::Cursor::new(Vec::new())).unwrap();
        writer.write_header(&trainer.header("test")).unwrap();
        let r = trainer.epoch(0, &mut writer, |_| {}).unwrap();
        assert_eq!(r.train_episodes, 8, "2 workers x 2 cycles x 2 episodes");
        assert_eq!(
            trainer.sac().updates(),
            4,
            "one synchronous update at a time"
        );
        let (a0, c0, t0) = trainer.workers[0].learner.sac.params();
        let (a1, c1, t1) = trainer.workers[1].learner.sac.params();
        assert!(
            a0 == a1 && c0 == c1 && t0 == t1,
            "replicas share parameters"
        );
        assert!(trainer.workers.iter().all(|w| !w.buffer.is_empty()));
    }

    #[test]
    fn continuous_goals_train_with_the_curriculum_and_replay() {
        let config = TrainConfig {
            goal_kind: GoalKind::Continuous,
            self_eval_p: 0.5,
            biased_reset_p: 0.5,
            cycles_per_epoch: 4,
            ..tiny("gn")
        };
        let mut trainer = Trainer::new(config.clone(), 2).unwrap();
        let mut writer = TraceWriter::new(std::io::Cursor::new(Vec::new())).unwrap();
        writer.write_header(&trainer.header("test")).unwrap();
        let r = trainer.epoch(0, &mut writer, |_| {}).unwrap();
        let bytes = writer.finish().unwrap().into_inner();
        // 3 blocks: no stack, S~2, S~3.
        assert_eq!(r.class_rates.len(), 3, "{:?}", r.class_rates);
        assert_eq!(r.curriculum.len(), 3);
        assert_eq!(r.train_episodes + r.self_eval_episodes, 8);
        assert!(
            r.self_eval_episodes > 0,
            "seed 2 draws a self-evaluation cycle"
        );
        let outcomes: usize = (0..3).map(|k| trainer.curriculum.outcomes(k)).sum();
        assert_eq!(outcomes as u64, r.self_eval_episodes);
        let trace = read_trace(&bytes).unwrap();
        let world = world_config(&trace.header).unwrap();
        let names: Vec<&str> = trace.metrics[0]
            .metrics
            .iter()
            .map(|m| m.name.as_str())
            .collect();
        assert!(
            names.iter().any(|n| n.starts_with("curriculum/p/")),
            "{names:?}"
        );
        let mut stacked = 0;
        let verdicts = replay_in_order(&world, &trace.episodes);
        for (ep, v) in trace.episodes.iter().zip(verdicts) {
            assert_eq!(ep.start.goal_kind, pb::GoalKind::Continuous as i32);
            stacked += ep.start.reset_kind.starts_with("stacked") as usize;
            assert!(v.verified(), "{:?}", v.divergence);
        }
        let _ = stacked;
    }

    #[test]
    fn five_block_continuous_runs_keep_the_base_clear_of_the_gripper_and_replay() {
        // The original's rule with more than 4 blocks: every goal's base and every training
        // table reset's block 0 at least 0.09 m (xy) from the gripper start.
        let config = |clear: bool| TrainConfig {
            goal_kind: GoalKind::Continuous,
            n_blocks: 5,
            biased_reset_p: 0.0,
            self_eval_p: 0.5,
            cycles_per_epoch: 4,
            trace_train_every: 1,
            base_clear_of_gripper: clear,
            ..tiny("gn")
        };
        let traced = |clear: bool| {
            let mut trainer = Trainer::new(config(clear), 6).unwrap();
            let mut writer = TraceWriter::new(std::io::Cursor::new(Vec::new())).unwrap();
            writer.write_header(&trainer.header("test")).unwrap();
            trainer.epoch(0, &mut writer, |_| {}).unwrap();
            read_trace(&writer.finish().unwrap().into_inner()).unwrap()
        };
        let trace = traced(true);
        let world = world_config(&trace.header).unwrap();
        let [sx, sy, _] = world.gripper_start_m;
        let from_start = |p: &[f32]| ((p[0] - sx).powi(2) + (p[1] - sy).powi(2)).sqrt();
        let mut kinds = std::collections::BTreeSet::new();
        for (ep, v) in trace
            .episodes
            .iter()
            .zip(replay_in_order(&world, &trace.episodes))
        {
            let phase = ep.start.phase;
            kinds.insert((phase, ep.start.reset_kind.clone()));
            assert!(
                from_start(&ep.start.desired_goal[..3]) >= goals::BASE_CLEAR_OF_START_XY_M,
                "the base of every goal is clear: {:?}",
                &ep.start.desired_goal[..3]
            );
            if ep.start.reset_kind == "semantic:clear-of-start" {
                let snapshot = World::restore(&ep.start.initial_snapshot).unwrap();
                let block0 = snapshot.block_positions()[0];
                assert!(from_start(&block0) >= goals::BASE_CLEAR_OF_START_XY_M);
            }
            assert!(v.verified(), "{:?}", v.divergence);
        }
        let train = pb::Phase::Train as i32;
        assert!(
            kinds.contains(&(train, "semantic:clear-of-start".to_string())),
            "{kinds:?}"
        );
        for phase in [pb::Phase::SelfEval, pb::Phase::Eval] {
            assert!(
                kinds.iter().any(|(p, _)| *p == phase as i32),
                "a {phase:?} episode is traced: {kinds:?}"
            );
        }
        assert!(
            kinds
                .iter()
                .filter(|(phase, _)| *phase != train)
                .all(|(_, kind)| kind == "semantic"),
            "evaluation and self-evaluation resets stay unbiased: {kinds:?}"
        );
        // Without the setting: the single draw and the plain table reset (runs before it).
        let before = traced(false);
        assert!(before
            .episodes
            .iter()
            .all(|ep| ["semantic", CONTINUED].contains(&ep.start.reset_kind.as_str())));
    }

    #[test]
    fn air_targets_lift_every_goal_of_a_one_block_run_and_replay() {
        let config = |p: f64| TrainConfig {
            goal_kind: GoalKind::Continuous,
            n_blocks: 1,
            curriculum: false,
            air_target_p: p,
            cycles_per_epoch: 3,
            trace_train_every: 1,
            eval_goals_per_class: 4,
            ..tiny("flat")
        };
        let traced = |p: f64| one_epoch_traced(config(p), 3);
        let table_z = goals::TABLE_BLOCK_Z_M;
        let trace = read_trace(&traced(1.0)).unwrap();
        assert!(trace.header.config_json.contains("\"air_target_p\":1.0"));
        let world = world_config(&trace.header).unwrap();
        let (mut train, mut eval) = (0, 0);
        for (ep, v) in trace
            .episodes
            .iter()
            .zip(replay_in_order(&world, &trace.episodes))
        {
            assert!(v.verified(), "{:?}", v.divergence);
            let z = ep.start.desired_goal[2];
            assert!(
                z > table_z && z < table_z + goals::AIR_TARGET_MAX_LIFT_M + 1e-6,
                "{z}"
            );
            if ep.start.phase == pb::Phase::Train as i32 {
                train += 1;
            } else {
                eval += 1;
            }
        }
        assert!(train >= 3 && eval >= 4, "{train} {eval}");
        // At 0 the goals stay on the table and the setting is not recorded.
        let plain = read_trace(&traced(0.0)).unwrap();
        assert!(!plain.header.config_json.contains("air_target_p"));
        assert!(plain
            .episodes
            .iter()
            .all(|ep| (ep.start.desired_goal[2] - table_z).abs() < 1e-6));
    }

    #[test]
    fn semantic_stacked_resets_start_training_cycles_on_a_stack_of_two_and_replay() {
        let config = |p: f64| TrainConfig {
            semantic_stacked_reset_p: p,
            cycles_per_epoch: 4,
            trace_train_every: 1,
            ..tiny("rn")
        };
        let traced = |p: f64| one_epoch_traced(config(p), 5);
        let trace = read_trace(&traced(1.0)).unwrap();
        assert!(trace
            .header
            .config_json
            .contains("\"semantic_stacked_reset_p\":1.0"));
        let world = world_config(&trace.header).unwrap();
        let mut starts = 0;
        for (ep, v) in trace
            .episodes
            .iter()
            .zip(replay_in_order(&world, &trace.episodes))
        {
            assert!(v.verified(), "{:?}", v.divergence);
            let kind = ep.start.reset_kind.as_str();
            if ep.start.phase == pb::Phase::Train as i32 {
                // A cycle's first episode starts on the stack; a later one continues (or,
                // after a fall, starts on a fresh stack).
                assert!(["stacked:2", CONTINUED].contains(&kind), "{kind}");
                starts += usize::from(kind == "stacked:2");
            } else {
                assert_eq!(kind, "semantic", "evaluation resets stay unbiased");
            }
        }
        assert!(starts >= 4, "one stacked start per cycle: {starts}");
        // At 0 the setting is not recorded and nothing is drawn for it: the run's bytes are
        // those of a build without the setting (the golden training hashes check those).
        let plain = traced(0.0);
        let trace = read_trace(&plain).unwrap();
        assert!(!trace
            .header
            .config_json
            .contains("semantic_stacked_reset_p"));
        assert!(trace
            .episodes
            .iter()
            .all(|ep| ["semantic", CONTINUED].contains(&ep.start.reset_kind.as_str())));
        let continuous = TrainConfig {
            goal_kind: GoalKind::Continuous,
            ..config(0.5)
        };
        assert!(continuous.validate("c.toml").is_err());
    }

    #[test]
    fn one_block_push_trains_with_a_biased_reset_it_cannot_draw_and_replays() {
        let config = TrainConfig {
            goal_kind: GoalKind::Continuous,
            n_blocks: 1,
            biased_reset_p: 1.0,
            self_eval_p: 0.0,
            ..tiny("flat")
        };
        let mut trainer = Trainer::new(config, 4).unwrap();
        let mut writer = TraceWriter::new(std::io::Cursor::new(Vec::new())).unwrap();
        writer.write_header(&trainer.header("test")).unwrap();
        let r = trainer.epoch(0, &mut writer, |_| {}).unwrap();
        assert_eq!(r.class_rates.len(), 1, "one block: the no-stack class only");
        assert_eq!(r.train_episodes, 4);
        let trace = read_trace(&writer.finish().unwrap().into_inner()).unwrap();
        let world = world_config(&trace.header).unwrap();
        assert_eq!(world.n_blocks, 1);
        for (ep, v) in trace
            .episodes
            .iter()
            .zip(replay_in_order(&world, &trace.episodes))
        {
            assert!(
                ["semantic", CONTINUED].contains(&ep.start.reset_kind.as_str()),
                "no stack of one block: {}",
                ep.start.reset_kind
            );
            assert!(v.verified(), "{:?}", v.divergence);
        }
    }

    #[test]
    fn one_block_needs_continuous_goals_and_the_flat_network() {
        let one = |arch: &str, kind| TrainConfig {
            goal_kind: kind,
            n_blocks: 1,
            ..tiny(arch)
        };
        assert!(one("flat", GoalKind::Continuous).validate("t.toml").is_ok());
        for (arch, kind) in [
            ("flat", GoalKind::Semantic),
            ("rn", GoalKind::Continuous),
            ("gn", GoalKind::Continuous),
        ] {
            let e = one(arch, kind).validate("t.toml").unwrap_err().to_string();
            assert!(
                e.contains("n_blocks") && e.contains("one block"),
                "{arch}: {e}"
            );
        }
    }
}
