//! One episode of a policy in the world, as trace records: the start record (with the reset's
//! seed and whole initial snapshot), one step record per control step, the end record.
//!
//! Shared by the scripted builder and training, and mirrored step for step by `replay`: what is
//! recorded here is exactly what replay recomputes.

use std::io::{Seek, Write};

use crate::sim::goals::{self, GoalKind, GoalLayout};
use crate::sim::world::{ResetKind, World, WorldConfig, WorldError};
use crate::trace::{self, pb, TraceError, TraceWriter};

/// Control steps per episode (8 s at 0.04 s).
pub const EPISODE_STEPS: u32 = 200;

/// What an episode is: everything needed to build its start record.
#[derive(Clone, Debug)]
pub struct EpisodeSpec {
    pub episode_id: u64,
    pub phase: pb::Phase,
    pub goal_kind: GoalKind,
    /// Evaluation class name ("S4", "S~3") or "" for a goal that belongs to none.
    pub goal_class: String,
    pub desired_goal: Vec<f32>,
    pub reset_kind: ResetKind,
    pub reset_seed: u64,
    /// The episode this one continues from, when it starts where that one ended rather than
    /// from the reset above ([`run_episode_in`]; its start record's reset kind is
    /// [`CONTINUED`]).
    pub continues: Option<u64>,
    /// Who acts, for example "scripted:bottom-up".
    pub policy: String,
    pub epoch: u32,
    pub steps: u32,
}

/// Where a rollout's records go.
pub trait RecordSink {
    fn start(&mut self, start: &pb::EpisodeStart);
    fn step(&mut self, step: &pb::Step);
    fn end(&mut self, end: &pb::EpisodeEnd);
    /// Whether step records need the world hash (a serialisation and hash of the whole world
    /// every step). A sink that only feeds the replay buffer does not.
    fn needs_world_hash(&self) -> bool {
        true
    }
}

/// Collects the records in memory.
#[derive(Default, Debug, Clone)]
pub struct Recorded {
    pub start: Option<pb::EpisodeStart>,
    pub steps: Vec<pb::Step>,
    pub end: Option<pb::EpisodeEnd>,
}

impl RecordSink for Recorded {
    fn start(&mut self, start: &pb::EpisodeStart) {
        self.start = Some(start.clone());
    }
    fn step(&mut self, step: &pb::Step) {
        self.steps.push(step.clone());
    }
    fn end(&mut self, end: &pb::EpisodeEnd) {
        self.end = Some(end.clone());
    }
}

/// The goal kind as the trace spells it.
pub fn goal_kind_to_pb(kind: GoalKind) -> pb::GoalKind {
    match kind {
        GoalKind::Semantic => pb::GoalKind::Semantic,
        GoalKind::Continuous => pb::GoalKind::Continuous,
    }
}

/// The achieved goal of a configuration, for either goal kind.
pub fn achieved_goal(kind: GoalKind, layout: GoalLayout, positions: &[[f32; 3]]) -> Vec<f32> {
    match kind {
        GoalKind::Semantic => goals::semantic_achieved(layout, positions),
        GoalKind::Continuous => goals::continuous_achieved(positions),
    }
}

/// Outcome of one rollout.
#[derive(Clone, Debug, PartialEq)]
pub struct Outcome {
    pub success_last_step: bool,
    pub success_ever: bool,
    pub steps: u32,
    pub final_positions: Vec<[f32; 3]>,
}

/// The start record's reset kind of an episode that continues from where another ended: its
/// initial snapshot is that episode's final state, not a reset (`EpisodeStart.continues_episode`
/// names the episode).
pub const CONTINUED: &str = "continued";

/// Runs `spec` from its reset with `policy` choosing each action, sending every record to `sink`.
pub fn run_episode(
    config: &WorldConfig,
    spec: &EpisodeSpec,
    policy: &mut dyn FnMut(&World) -> [f32; 4],
    sink: &mut dyn RecordSink,
) -> Result<Outcome, WorldError> {
    let mut world = World::new(config, spec.reset_kind, spec.reset_seed)?;
    run_episode_in(&mut world, spec, policy, sink)
}

/// Runs `spec` in `world` as it is (just reset, or where an earlier episode left it when
/// `spec.continues` is set), leaving it where the episode ends.
pub fn run_episode_in(
    world: &mut World,
    spec: &EpisodeSpec,
    policy: &mut dyn FnMut(&World) -> [f32; 4],
    sink: &mut dyn RecordSink,
) -> Result<Outcome, WorldError> {
    let n_blocks = world.n_blocks();
    let layout = GoalLayout::new(n_blocks).map_err(|_| WorldError::BlockCount { n_blocks })?;
    let kind = spec.goal_kind;
    let initial_achieved = achieved_goal(kind, layout, &world.block_positions());
    sink.start(&pb::EpisodeStart {
        episode_id: spec.episode_id,
        phase: spec.phase as i32,
        goal_kind: goal_kind_to_pb(kind) as i32,
        goal_class: spec.goal_class.clone(),
        desired_goal: spec.desired_goal.clone(),
        reset_seed: spec.reset_seed,
        reset_kind: match spec.continues {
            Some(_) => CONTINUED.to_string(),
            None => spec.reset_kind.label(),
        },
        continues_episode: spec.continues,
        initial_snapshot: world.snapshot(),
        initial_observation: world.observation(),
        initial_achieved_goal: initial_achieved,
        policy: spec.policy.clone(),
        epoch: spec.epoch,
    });
    let mut ever = false;
    let mut last = false;
    let mut return_sum = 0.0f32;
    let hash_states = sink.needs_world_hash();
    let mut achieved = Vec::new();
    for t in 0..spec.steps {
        let action = policy(world);
        world.step(action);
        achieved = achieved_goal(kind, layout, &world.block_positions());
        let reward = goals::reward(kind, layout, &achieved, &spec.desired_goal);
        last = goals::success(kind, layout, &achieved, &spec.desired_goal);
        ever |= last;
        return_sum += reward;
        sink.step(&pb::Step {
            episode_id: spec.episode_id,
            t,
            action: action.to_vec(),
            observation: world.observation(),
            achieved_goal: achieved.clone(),
            reward: Some(reward),
            world_hash: Vec::new(),
            world_xxh3: if hash_states {
                world.state_xxh3().to_vec()
            } else {
                Vec::new()
            },
        });
    }
    sink.end(&pb::EpisodeEnd {
        episode_id: spec.episode_id,
        steps: spec.steps,
        success_last_step: last,
        success_ever: ever,
        final_achieved_goal: achieved,
        return_sum: Some(return_sum),
    });
    Ok(Outcome {
        success_last_step: last,
        success_ever: ever,
        steps: spec.steps,
        final_positions: world.block_positions(),
    })
}

/// Crate versions that decide a trace's bits, read from Cargo.lock at build time.
pub fn crate_versions() -> Vec<pb::NameVersion> {
    let mut out = vec![pb::NameVersion {
        name: "autotelic".into(),
        version: env!("CARGO_PKG_VERSION").into(),
    }];
    for line in env!("AUTOTELIC_LOCKED_VERSIONS")
        .split(',')
        .filter(|s| !s.is_empty())
    {
        if let Some((name, version)) = line.split_once('=') {
            out.push(pb::NameVersion {
                name: name.into(),
                version: version.into(),
            });
        }
    }
    out
}

/// A run header for a trace recorded with `config`.
pub fn run_header(
    config: &WorldConfig,
    goal_kind: GoalKind,
    run_seed: u64,
    seeds: Vec<pb::NamedSeed>,
    config_json: String,
    command: &str,
) -> pb::RunHeader {
    pb::RunHeader {
        format_version: trace::FORMAT_VERSION,
        program: "autotelic".into(),
        crate_version: env!("CARGO_PKG_VERSION").into(),
        crate_versions: crate_versions(),
        run_seed,
        seeds,
        config_json,
        n_blocks: config.n_blocks as u32,
        goal_kind: goal_kind_to_pb(goal_kind) as i32,
        world_config_json: serde_json::to_string(config).expect("world config serialises"),
        matmul_kernel: String::new(),
        created_by_command: command.into(),
        // Set by a training run (`Trainer::header`); a demonstration has no processes.
        processes: None,
        workers_per_process: None,
        mpi_library: String::new(),
    }
}

/// Sends rollout records to a trace writer, keeping the first write error.
pub struct WriterSink<'a, W: Write + Seek> {
    pub writer: &'a mut TraceWriter<W>,
    pub error: Option<TraceError>,
}

impl<W: Write + Seek> WriterSink<'_, W> {
    fn keep(&mut self, r: Result<(), TraceError>) {
        if let (Err(e), None) = (r, &self.error) {
            self.error = Some(e);
        }
    }
}

impl<W: Write + Seek> RecordSink for WriterSink<'_, W> {
    fn start(&mut self, start: &pb::EpisodeStart) {
        let r = self.writer.start_episode(start);
        self.keep(r);
    }
    fn step(&mut self, step: &pb::Step) {
        let r = self.writer.step(step);
        self.keep(r);
    }
    fn end(&mut self, end: &pb::EpisodeEnd) {
        let r = self.writer.end_episode(end);
        self.keep(r);
    }
}
