//! The training loop, read top to bottom (semantic goals, one worker):
//!
//! for each epoch, for each cycle:
//!   1. `episodes_per_cycle` episodes, each pursuing a goal drawn from the discovered ones with
//!      the stochastic policy; an episode that touches a held-out goal is dropped whole;
//!      otherwise it is stored, feeds the observation normaliser and adds its final
//!      configuration to the discovered goals;
//!   2. `updates_per_cycle` SAC updates on MC-HER batches;
//! then every `eval_every_epochs`: 24 goals of every evaluation class with the deterministic
//! policy from fresh resets, every one written to the trace in full, and the epoch's metrics.

use std::io::{Seek, Write};
use std::time::Instant;

use crate::agent::{AnySac, Arch, Batch as SacBatch, Dims, GoalObs, SacConfig};
use crate::goals::{self, GoalKind, GoalLayout};
use crate::nn::{matmul_kernel, AdamConfig};
use crate::rng::Rng;
use crate::rollout::{run_episode, run_header, EpisodeSpec, RecordSink, Recorded, WriterSink};
use crate::trace::{pb, TraceError, TraceWriter};
use crate::train::buffer::{EpisodeShape, ReplayBuffer, StoredEpisode};
use crate::train::config::TrainConfig;
use crate::train::discovery::{touches_held_out, DiscoveredGoals};
use crate::train::her::sample_batch;
use crate::train::normalizer::Normalizer;
use crate::world::{ResetKind, World, WorldConfig, ACTION_LEN};

/// What one epoch measured.
#[derive(Clone, Debug, PartialEq)]
pub struct EpochReport {
    pub epoch: u32,
    /// (class, last-step success rate) of the evaluation, if one ran.
    pub class_rates: Vec<(String, f32)>,
    pub global_success_rate: Option<f32>,
    pub critic_loss: f32,
    pub policy_loss: f32,
    pub train_episodes: u64,
    pub held_out_dropped: u64,
    pub discovered_goals: usize,
    pub env_steps_per_sec: f64,
    pub updates_per_sec: f64,
}

#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error("{0}")]
    Trace(#[from] TraceError),
    #[error("{0}")]
    World(#[from] crate::world::WorldError),
    #[error("{0}")]
    Goal(#[from] crate::goals::GoalError),
    #[error("{0}")]
    Config(#[from] crate::train::config::ConfigError),
}

/// The learner and everything it keeps between cycles.
pub struct Trainer {
    pub config: TrainConfig,
    pub world: WorldConfig,
    layout: GoalLayout,
    seed: u64,
    sac: AnySac,
    buffer: ReplayBuffer,
    obs_norm: Normalizer,
    discovered: DiscoveredGoals,
    /// Independent named streams, all derived from the run seed.
    goal_rng: Rng,
    noise_rng: Rng,
    batch_rng: Rng,
    buffer_rng: Rng,
    episodes_started: u64,
    held_out_dropped: u64,
}

/// Sends records to a trace writer when there is one, and keeps them for the buffer.
struct TrainSink<'a, W: Write + Seek> {
    writer: Option<WriterSink<'a, W>>,
    kept: Recorded,
}

impl<W: Write + Seek> RecordSink for TrainSink<'_, W> {
    fn needs_world_hash(&self) -> bool {
        // Only a traced episode needs it; the buffer never reads it.
        self.writer.is_some()
    }
    fn start(&mut self, s: &pb::EpisodeStart) {
        if let Some(w) = self.writer.as_mut() {
            w.start(s);
        }
        self.kept.start(s);
    }
    fn step(&mut self, s: &pb::Step) {
        if let Some(w) = self.writer.as_mut() {
            w.step(s);
        }
        self.kept.step(s);
    }
    fn end(&mut self, e: &pb::EpisodeEnd) {
        if let Some(w) = self.writer.as_mut() {
            w.end(e);
        }
        self.kept.end(e);
    }
}

impl Trainer {
    pub fn new(config: TrainConfig, seed: u64) -> Result<Trainer, TrainError> {
        config.validate("config")?;
        let world = WorldConfig {
            n_blocks: config.n_blocks,
            ..WorldConfig::default()
        };
        world.validate()?;
        let layout = GoalLayout::new(config.n_blocks)?;
        let arch: Arch = config.arch.parse().expect("validated");
        let sac_config = SacConfig {
            gamma: config.gamma,
            alpha: config.alpha,
            polyak: config.polyak,
            target_every: config.target_update_every,
            adam: AdamConfig {
                lr: config.lr,
                ..AdamConfig::default()
            },
        };
        let sac = AnySac::new(
            arch,
            Dims::semantic(config.n_blocks),
            sac_config,
            Rng::derive_seed(seed, "networks", 0),
        );
        let shape = EpisodeShape {
            obs_len: world.obs_len(),
            goal_len: layout.semantic_len(),
            action_len: ACTION_LEN,
            steps: config.episode_steps as usize,
        };
        Ok(Trainer {
            buffer: ReplayBuffer::new(shape, config.buffer_episodes),
            obs_norm: Normalizer::new(world.obs_len()),
            discovered: DiscoveredGoals::new(),
            goal_rng: Rng::derive(seed, "goals", 0),
            noise_rng: Rng::derive(seed, "noise", 0),
            batch_rng: Rng::derive(seed, "batches", 0),
            buffer_rng: Rng::derive(seed, "buffer", 0),
            episodes_started: 0,
            held_out_dropped: 0,
            sac,
            layout,
            world,
            config,
            seed,
        })
    }

    /// The seeds a trace header records.
    pub fn seeds(&self) -> Vec<pb::NamedSeed> {
        [
            "networks",
            "goals",
            "noise",
            "batches",
            "buffer",
            "reset",
            "eval-goals",
        ]
        .iter()
        .map(|name| pb::NamedSeed {
            name: name.to_string(),
            seed: Rng::derive_seed(self.seed, name, 0),
        })
        .chain(std::iter::once(pb::NamedSeed {
            name: "run".into(),
            seed: self.seed,
        }))
        .collect()
    }

    pub fn header(&self, command: &str) -> pb::RunHeader {
        let config_json = serde_json::to_string(&self.config).expect("config serialises");
        let mut h = run_header(
            &self.world,
            GoalKind::Semantic,
            self.seed,
            self.seeds(),
            config_json,
            command,
        );
        h.matmul_kernel = matmul_kernel();
        h
    }

    /// The policy's action in `world`: stochastic (noise from the run's stream) or
    /// deterministic (tanh of the mean).
    fn act(&mut self, world: &World, goal: &[f32], deterministic: bool) -> [f32; 4] {
        let mut obs = world.observation();
        self.obs_norm.normalize(&mut obs);
        let ag = goals::semantic_achieved(self.layout, &world.block_positions());
        let x = GoalObs {
            obs: &obs,
            ag: &ag,
            g: goal,
            batch: 1,
        };
        let mut out = [0.0f32; 4];
        if deterministic {
            self.sac.act(&x, None, &mut out);
        } else {
            let eps: Vec<f32> = (0..ACTION_LEN)
                .map(|_| self.noise_rng.normal_f32())
                .collect();
            self.sac.act(&x, Some(&eps), &mut out);
        }
        out
    }

    /// Runs one episode; writes it to `writer` when given.
    fn episode<W: Write + Seek>(
        &mut self,
        spec: &EpisodeSpec,
        deterministic: bool,
        writer: Option<&mut TraceWriter<W>>,
    ) -> Result<Recorded, TrainError> {
        let world_config = self.world.clone();
        let goal = spec.desired_goal.clone();
        let mut sink = TrainSink {
            writer: writer.map(|w| WriterSink {
                writer: w,
                error: None,
            }),
            kept: Recorded::default(),
        };
        let mut policy = |w: &World| self.act(w, &goal, deterministic);
        run_episode(&world_config, spec, &mut policy, &mut sink)?;
        if let Some(e) = sink.writer.and_then(|w| w.error) {
            return Err(e.into());
        }
        Ok(sink.kept)
    }

    fn next_spec(
        &mut self,
        phase: pb::Phase,
        class: String,
        goal: Vec<f32>,
        epoch: u32,
    ) -> EpisodeSpec {
        let episode_id = self.episodes_started;
        self.episodes_started += 1;
        EpisodeSpec {
            episode_id,
            phase,
            goal_kind: GoalKind::Semantic,
            goal_class: class,
            desired_goal: goal,
            reset_kind: ResetKind::Semantic,
            reset_seed: Rng::derive_seed(self.seed, "reset", episode_id),
            policy: format!(
                "sac:{}:{}",
                self.config.arch,
                if phase == pb::Phase::Eval {
                    "deterministic"
                } else {
                    "stochastic"
                }
            ),
            epoch,
            steps: self.config.episode_steps,
        }
    }

    /// One training epoch and its evaluation.
    pub fn epoch<W: Write + Seek>(
        &mut self,
        epoch: u32,
        writer: &mut TraceWriter<W>,
        mut on_cycle: impl FnMut(u32),
    ) -> Result<EpochReport, TrainError> {
        let (gl, ol) = (self.layout.semantic_len(), self.world.obs_len());
        let mut env_steps = 0u64;
        let mut env_secs = 0.0f64;
        let mut update_secs = 0.0f64;
        let mut updates = 0u64;
        let (mut critic_loss, mut policy_loss) = (0.0f64, 0.0f64);
        let mut train_episodes = 0u64;
        for cycle in 0..self.config.cycles_per_epoch {
            let t0 = Instant::now();
            for _ in 0..self.config.episodes_per_cycle {
                let goal = self.discovered.sample(self.layout, &mut self.goal_rng);
                let class = goals::classify_semantic(self.layout, &goal)
                    .map(|c| c.name().to_string())
                    .unwrap_or_default();
                let spec = self.next_spec(pb::Phase::Train, class, goal, epoch);
                let every = u64::from(self.config.trace_train_every);
                let traced = every > 0 && spec.episode_id % every == 0;
                let rec =
                    self.episode(&spec, false, if traced { Some(&mut *writer) } else { None })?;
                train_episodes += 1;
                env_steps += rec.steps.len() as u64;
                let stored = to_stored(&rec, &spec.desired_goal);
                let achieved = stored.achieved.chunks_exact(gl);
                // Held-out goals never reach the learner: not the buffer, not the
                // normaliser, not goal discovery (the last step included).
                if touches_held_out(self.config.scenario, self.layout, achieved) {
                    self.held_out_dropped += 1;
                    continue;
                }
                self.obs_norm.update(&stored.obs);
                self.discovered.add(stored.achieved_at(stored.steps, gl));
                self.buffer
                    .store(stored, &mut self.buffer_rng)
                    .expect("shapes follow the config");
            }
            self.obs_norm.recompute();
            env_secs += t0.elapsed().as_secs_f64();
            let t1 = Instant::now();
            if !self.buffer.is_empty() {
                for _ in 0..self.config.updates_per_cycle {
                    let n = self.config.batch_size;
                    let mut b = sample_batch(
                        &self.buffer,
                        GoalKind::Semantic,
                        self.layout,
                        n,
                        self.config.her_future_p,
                        &mut self.batch_rng,
                    );
                    for row in b
                        .obs
                        .chunks_exact_mut(ol)
                        .chain(b.obs_next.chunks_exact_mut(ol))
                    {
                        self.obs_norm.normalize(row);
                    }
                    let eps_next: Vec<f32> = (0..n * ACTION_LEN)
                        .map(|_| self.noise_rng.normal_f32())
                        .collect();
                    let eps_pi: Vec<f32> = (0..n * ACTION_LEN)
                        .map(|_| self.noise_rng.normal_f32())
                        .collect();
                    let batch = SacBatch {
                        obs: &b.obs,
                        ag: &b.achieved,
                        g: &b.goal,
                        obs_next: &b.obs_next,
                        ag_next: &b.achieved_next,
                        actions: &b.actions,
                        rewards: &b.rewards,
                        batch: n,
                    };
                    let stats = self.sac.update(&batch, &eps_next, &eps_pi);
                    critic_loss += f64::from(stats.critic_loss);
                    policy_loss += f64::from(stats.policy_loss);
                    updates += 1;
                }
            }
            update_secs += t1.elapsed().as_secs_f64();
            on_cycle(cycle + 1);
        }
        let evaluate =
            self.config.eval_every_epochs > 0 && (epoch + 1) % self.config.eval_every_epochs == 0;
        let mut class_rates = Vec::new();
        if evaluate {
            for class in goals::classes_for(self.config.n_blocks) {
                let mut rng = Rng::derive(
                    self.seed,
                    "eval-goals",
                    u64::from(epoch) * 64 + class.index() as u64,
                );
                let goals_ = goals::sample_class(
                    self.layout,
                    class,
                    &mut rng,
                    self.config.eval_goals_per_class,
                );
                let mut successes = 0usize;
                for goal in goals_ {
                    let spec =
                        self.next_spec(pb::Phase::Eval, class.name().to_string(), goal, epoch);
                    let rec = self.episode(&spec, true, Some(&mut *writer))?;
                    successes += rec.end.as_ref().is_some_and(|e| e.success_last_step) as usize;
                }
                class_rates.push((
                    class.name().to_string(),
                    successes as f32 / self.config.eval_goals_per_class.max(1) as f32,
                ));
            }
        }
        let global = (!class_rates.is_empty())
            .then(|| class_rates.iter().map(|(_, r)| r).sum::<f32>() / class_rates.len() as f32);
        let report = EpochReport {
            epoch,
            global_success_rate: global,
            critic_loss: (critic_loss / updates.max(1) as f64) as f32,
            policy_loss: (policy_loss / updates.max(1) as f64) as f32,
            train_episodes,
            held_out_dropped: self.held_out_dropped,
            discovered_goals: self.discovered.len(),
            env_steps_per_sec: env_steps as f64 / env_secs.max(1e-9),
            updates_per_sec: updates as f64 / update_secs.max(1e-9),
            class_rates,
        };
        writer.write_metrics(&metrics_record(&report, self.config.eval_goals_per_class))?;
        Ok(report)
    }
}

/// The epoch's metrics record. Wall-clock throughput stays out of it (it is shown on the
/// progress bar): everything in a trace is a function of the seed.
fn metrics_record(r: &EpochReport, per_class: usize) -> pb::EpochMetrics {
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
        metrics: vec![
            metric("critic_loss", f64::from(r.critic_loss)),
            metric("policy_loss", f64::from(r.policy_loss)),
            metric("train_episodes", r.train_episodes as f64),
            metric("held_out_dropped", r.held_out_dropped as f64),
            metric("discovered_goals", r.discovered_goals as f64),
        ],
    }
}

/// The buffer's view of a recorded episode.
fn to_stored(rec: &Recorded, goal: &[f32]) -> StoredEpisode {
    let start = rec.start.as_ref().expect("a rollout starts");
    let mut e = StoredEpisode {
        obs: start.initial_observation.clone(),
        achieved: start.initial_achieved_goal.clone(),
        actions: Vec::new(),
        goal: goal.to_vec(),
        steps: rec.steps.len(),
        class: 0,
    };
    for s in &rec.steps {
        e.obs.extend_from_slice(&s.observation);
        e.achieved.extend_from_slice(&s.achieved_goal);
        e.actions.extend_from_slice(&s.action);
    }
    e
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::replay::{replay_episode, world_config};
    use crate::trace::read_trace;

    fn tiny(arch: &str) -> TrainConfig {
        TrainConfig {
            arch: arch.into(),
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

    fn run(config: TrainConfig, seed: u64) -> Vec<u8> {
        let mut trainer = Trainer::new(config, seed).unwrap();
        let mut writer = TraceWriter::new(std::io::Cursor::new(Vec::new())).unwrap();
        writer.write_header(&trainer.header("test")).unwrap();
        let report = trainer.epoch(0, &mut writer, |_| {}).unwrap();
        assert_eq!(
            report.class_rates.len(),
            6,
            "3 blocks: six evaluation classes"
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
            for ep in &trace.episodes {
                let v = replay_episode(&config, ep);
                assert!(v.verified(), "{arch}: {:?}", v.divergence);
            }
        }
    }

    #[test]
    fn every_training_episode_is_stored_or_dropped() {
        // The held-out filter itself is tested in `discovery`; here, its accounting.
        let mut config = tiny("flat");
        config.scenario = crate::goals::TransferScenario::PyramidsAndStacks;
        let mut trainer = Trainer::new(config, 1).unwrap();
        let mut writer = TraceWriter::new(std::io::Cursor::new(Vec::new())).unwrap();
        writer.write_header(&trainer.header("test")).unwrap();
        let r = trainer.epoch(0, &mut writer, |_| {}).unwrap();
        assert_eq!(r.train_episodes, 4);
        assert_eq!(trainer.buffer.len() as u64 + r.held_out_dropped, 4);
    }
}
