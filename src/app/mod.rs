//! Commands of the `autotelic` binary that are more than argument parsing: the scripted demo
//! that writes a trace, and the world and replay benchmarks.

use std::io::{Seek, Write};
use std::path::Path;
use std::time::Instant;

use crate::sim::demo::{plan, Builder, Strategy};
use crate::sim::goals::{self, GoalKind, GoalLayout, SemanticClass};
use crate::analysis::replay::{replay_episode, world_config};
use crate::sim::rng::Rng;
use crate::trace::rollout::{run_episode, run_header, EpisodeSpec, WriterSink, EPISODE_STEPS};
use crate::trace::{self, pb, TraceError, TraceWriter};
use crate::sim::world::{ResetKind, World, WorldConfig};

/// What `autotelic demo` runs.
#[derive(Clone, Debug)]
pub struct DemoOptions {
    /// Classes to build; each gets `episodes` sampled goals.
    pub classes: Vec<SemanticClass>,
    /// An explicit goal instead of sampled ones.
    pub goal: Option<Vec<f32>>,
    pub episodes: usize,
    pub seed: u64,
    pub strategy: Strategy,
    /// How the builder carries a stack: largest action and its largest change per step.
    pub carry_max_action: f32,
    pub carry_ramp_per_step: f32,
    pub world: WorldConfig,
    /// The command line, recorded in the run header.
    pub command: String,
}

/// Success counts of one class in a demo.
#[derive(Clone, Debug, PartialEq)]
pub struct ClassTally {
    pub class: String,
    pub episodes: usize,
    pub success_last_step: usize,
    pub success_ever: usize,
    pub plan_failures: usize,
}

#[derive(Debug, thiserror::Error)]
pub enum AppError {
    #[error("{0}")]
    Trace(#[from] TraceError),
    #[error("{0}")]
    World(#[from] crate::sim::world::WorldError),
    #[error("{0}")]
    Goal(#[from] crate::sim::goals::GoalError),
    #[error("{0}")]
    Replay(#[from] crate::analysis::replay::ReplayError),
    #[error("{0}")]
    Usage(String),
}

/// Runs the scripted builder and writes every episode to `writer`.
pub fn run_demo<W: Write + Seek>(
    opts: &DemoOptions,
    writer: &mut TraceWriter<W>,
    mut progress: impl FnMut(usize, usize),
) -> Result<Vec<ClassTally>, AppError> {
    let layout = GoalLayout::new(opts.world.n_blocks)?;
    let seeds = vec![
        pb::NamedSeed {
            name: "run".into(),
            seed: opts.seed,
        },
        pb::NamedSeed {
            name: "goals".into(),
            seed: Rng::derive_seed(opts.seed, "goals", 0),
        },
        pb::NamedSeed {
            name: "reset".into(),
            seed: Rng::derive_seed(opts.seed, "reset", 0),
        },
        pb::NamedSeed {
            name: "plan".into(),
            seed: Rng::derive_seed(opts.seed, "plan", 0),
        },
    ];
    let config_json = serde_json::json!({
        "command": "demo",
        "strategy": opts.strategy.name(),
        "carry_max_action": opts.carry_max_action,
        "carry_ramp_per_step": opts.carry_ramp_per_step,
        "episodes_per_class": opts.episodes,
        "classes": opts.classes.iter().map(|c| c.name()).collect::<Vec<_>>(),
        "goal": opts.goal,
    })
    .to_string();
    writer.write_header(&run_header(
        &opts.world,
        GoalKind::Semantic,
        opts.seed,
        seeds,
        config_json,
        &opts.command,
    ))?;
    let mut jobs: Vec<(String, Vec<f32>)> = Vec::new();
    if let Some(goal) = &opts.goal {
        goals::validate_goal(GoalKind::Semantic, layout, goal)?;
        let class = goals::classify_semantic(layout, goal)
            .map(|c| c.name().to_string())
            .unwrap_or_default();
        for _ in 0..opts.episodes {
            jobs.push((class.clone(), goal.clone()));
        }
    } else {
        for &class in &opts.classes {
            let mut rng = Rng::derive(opts.seed, "goals", class.index() as u64);
            for g in goals::sample_class(layout, class, &mut rng, opts.episodes) {
                jobs.push((class.name().to_string(), g));
            }
        }
    }
    let mut tallies: Vec<ClassTally> = Vec::new();
    let total = jobs.len();
    for (episode_id, (class, goal)) in jobs.into_iter().enumerate() {
        let episode_id = episode_id as u64;
        let spec = EpisodeSpec {
            episode_id,
            phase: pb::Phase::Demo,
            goal_kind: GoalKind::Semantic,
            goal_class: class.clone(),
            desired_goal: goal.clone(),
            reset_kind: ResetKind::Semantic,
            reset_seed: Rng::derive_seed(opts.seed, "reset", episode_id),
            policy: format!("scripted:{}", opts.strategy.name()),
            epoch: 0,
            steps: EPISODE_STEPS,
        };
        let mut plan_rng = Rng::derive(opts.seed, "plan", episode_id);
        let mut builder: Option<Builder> = None;
        let mut plan_failed = false;
        let strategy = opts.strategy;
        let mut policy = |world: &World| -> [f32; 4] {
            if builder.is_none() && !plan_failed {
                match plan(
                    layout,
                    &goal,
                    &world.block_positions(),
                    strategy,
                    &mut plan_rng,
                ) {
                    Ok(moves) => {
                        builder = Some(
                            Builder::new(moves)
                                .with_carry(opts.carry_max_action, opts.carry_ramp_per_step),
                        )
                    }
                    Err(_) => plan_failed = true,
                }
            }
            match builder.as_mut() {
                Some(b) => b.act(world),
                None => [0.0; 4],
            }
        };
        let mut sink = WriterSink {
            writer,
            error: None,
        };
        let outcome = run_episode(&opts.world, &spec, &mut policy, &mut sink)?;
        if let Some(e) = sink.error {
            return Err(e.into());
        }
        let tally = match tallies.iter_mut().find(|t| t.class == class) {
            Some(t) => t,
            None => {
                tallies.push(ClassTally {
                    class: class.clone(),
                    episodes: 0,
                    success_last_step: 0,
                    success_ever: 0,
                    plan_failures: 0,
                });
                tallies.last_mut().expect("just pushed")
            }
        };
        tally.episodes += 1;
        tally.success_last_step += outcome.success_last_step as usize;
        tally.success_ever += outcome.success_ever as usize;
        tally.plan_failures += plan_failed as usize;
        progress(episode_id as usize + 1, total);
    }
    Ok(tallies)
}

/// World throughput: control steps per second with random actions and a reset every 200 steps,
/// on the calling thread.
pub fn bench_world(config: &WorldConfig, steps: u64, seed: u64) -> Result<f64, AppError> {
    let mut rng = Rng::new(seed);
    let mut world = World::new(config, ResetKind::Semantic, rng.next_u64())?;
    let start = Instant::now();
    for i in 0..steps {
        if i > 0 && i % EPISODE_STEPS as u64 == 0 {
            world = World::new(config, ResetKind::Semantic, rng.next_u64())?;
        }
        let a = [
            rng.range_f32(-1.0, 1.0),
            rng.range_f32(-1.0, 1.0),
            rng.range_f32(-1.0, 1.0),
            rng.range_f32(-1.0, 1.0),
        ];
        world.step(a);
        std::hint::black_box(world.observation());
    }
    Ok(steps as f64 / start.elapsed().as_secs_f64())
}

/// Rollout throughput: control steps per second of `episodes` 200-step episodes with an
/// untrained `arch` policy (deterministic), 5 blocks, semantic goals: the world, the
/// observation, the achieved goal and a batch-1 actor forward every step, as in training.
pub fn bench_rollout(arch: crate::learn::agent::Arch, episodes: u32) -> Result<f64, AppError> {
    use crate::learn::agent::{AnySac, Dims, SacConfig};
    let config = WorldConfig::default();
    let layout = GoalLayout::new(config.n_blocks)?;
    let sac = AnySac::new(
        arch,
        Dims::semantic(config.n_blocks),
        SacConfig::default(),
        0,
    );
    let mut learner =
        crate::learn::train::learner::Learner::new(sac, GoalKind::Semantic, layout, config.obs_len());
    let mut rng = Rng::new(3);
    let start = Instant::now();
    let mut steps = 0u64;
    for _ in 0..episodes.max(1) {
        let goal = goals::random_semantic_goal(layout, &mut rng);
        let mut world = World::new(&config, ResetKind::Semantic, rng.next_u64())?;
        for _ in 0..EPISODE_STEPS {
            let obs = world.observation();
            let ag = goals::semantic_achieved(layout, &world.block_positions());
            let a = learner.act(&obs, &ag, &goal, None);
            world.step(a);
            steps += 1;
        }
    }
    Ok(steps as f64 / start.elapsed().as_secs_f64())
}

/// Replay throughput: verified steps per second over a whole trace, on the calling thread.
pub fn bench_replay(path: &Path) -> Result<(f64, u64), AppError> {
    let trace = trace::read_trace_file(path)?;
    let config = world_config(&trace.header)?;
    let start = Instant::now();
    let mut steps = 0u64;
    for ep in &trace.episodes {
        let v = replay_episode(&config, ep);
        steps += v.steps_verified as u64;
    }
    Ok((steps as f64 / start.elapsed().as_secs_f64(), steps))
}

/// Last-step success rate per evaluation class of a policy drawing uniform random actions: the
/// floor a learning curve is read against; with the mean reward at the last step (blocks whose
/// entries match, or blocks placed).
///
/// `kind` picks the classes: the semantic evaluation classes (C1 ... S5), or the continuous
/// classes 0..=min(n - 1, 4) (no stack, S~2 ...) with their targets drawn around the gripper
/// start as in training's evaluation. Goals, resets and actions come from streams of `seed`.
pub fn random_policy_success(
    config: &WorldConfig,
    kind: GoalKind,
    goals_per_class: usize,
    seed: u64,
) -> Result<Vec<(String, f64, f64)>, AppError> {
    let layout = GoalLayout::new(config.n_blocks)?;
    let classes: Vec<(String, Vec<Vec<f32>>)> = match kind {
        GoalKind::Semantic => goals::classes_for(config.n_blocks)
            .into_iter()
            .map(|class| {
                let mut rng = Rng::derive(seed, "goals", class.index() as u64);
                let g = goals::sample_class(layout, class, &mut rng, goals_per_class);
                (class.name().to_string(), g)
            })
            .collect(),
        GoalKind::Continuous => {
            let [gx, gy, _] = config.gripper_start_m;
            goals::continuous_classes_for(config.n_blocks)
                .into_iter()
                .map(|k| {
                    let mut rng = Rng::derive(seed, "goals", k as u64);
                    let g = goals::sample_continuous_class(
                        layout,
                        k,
                        [gx, gy],
                        &mut rng,
                        goals_per_class,
                    );
                    let name = goals::continuous_class_name(k).unwrap_or("").to_string();
                    (name, g)
                })
                .collect()
        }
    };
    let mut out = Vec::new();
    let mut episode_id = 0u64;
    for (class_name, class_goals) in classes {
        let mut successes = 0usize;
        let mut reward = 0.0f64;
        for goal in class_goals {
            let spec = EpisodeSpec {
                episode_id,
                phase: pb::Phase::Eval,
                goal_kind: kind,
                goal_class: class_name.clone(),
                desired_goal: goal,
                reset_kind: ResetKind::Semantic,
                reset_seed: Rng::derive_seed(seed, "reset", episode_id),
                policy: "random".into(),
                epoch: 0,
                steps: EPISODE_STEPS,
            };
            let mut actions = Rng::derive(seed, "actions", episode_id);
            let mut policy = |_: &World| [0; 4].map(|_: i32| actions.range_f32(-1.0, 1.0));
            let mut sink = crate::trace::rollout::Recorded::default();
            successes +=
                run_episode(config, &spec, &mut policy, &mut sink)?.success_last_step as usize;
            reward += sink
                .steps
                .last()
                .and_then(|s| s.reward)
                .map_or(0.0, f64::from);
            episode_id += 1;
        }
        let n = goals_per_class.max(1) as f64;
        out.push((class_name, successes as f64 / n, reward / n));
    }
    Ok(out)
}
