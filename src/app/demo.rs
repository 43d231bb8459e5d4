//! `autotelic demo`: the scripted builder on sampled goals of evaluation classes (or one
//! explicit goal), every episode written to a trace, with per-class success.

use std::io::{Seek, Write};
use std::path::Path;

use super::{Error, Progress};
use crate::sim::demo::{plan, Builder, Strategy};
use crate::sim::goals::{self, GoalKind, GoalLayout, SemanticClass};
use crate::sim::rng::Rng;
use crate::sim::world::{ResetKind, World, WorldConfig};
use crate::trace::rollout::{run_episode, run_header, EpisodeSpec, WriterSink, EPISODE_STEPS};
use crate::trace::{pb, TraceWriter};

/// Who acts in a demo.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DemoPolicy {
    /// The scripted builder, by its strategy.
    Scripted,
    /// Uniform random actions in [-1, 1]^4 (the random policy of the baselines), from stream
    /// `actions` of the run seed for each episode: the floor a trained agent is read against,
    /// as a trace that the report replays like any other.
    Random,
}

crate::named_enum!(DemoPolicy, "demo policy", {
    Scripted => "scripted",
    Random => "random",
});

/// What `autotelic demo` runs.
#[derive(Clone, Debug)]
pub struct DemoOptions {
    /// Classes to build; each gets `episodes` sampled goals.
    pub classes: Vec<SemanticClass>,
    /// An explicit goal instead of sampled ones.
    pub goal: Option<Vec<f32>>,
    pub episodes: usize,
    pub seed: u64,
    pub policy: DemoPolicy,
    /// The scripted builder's strategy (unused by the random policy).
    pub strategy: Strategy,
    /// How the builder carries a stack: largest action and its largest change per step.
    pub carry_max_action: f32,
    pub carry_ramp_per_step: f32,
    pub world: WorldConfig,
    /// The command line, recorded in the run header.
    pub command: String,
}

impl DemoOptions {
    /// Refuses settings that cannot work (a usage error).
    pub fn check(&self) -> Result<(), Error> {
        let (max, ramp) = (self.carry_max_action, self.carry_ramp_per_step);
        if !(max.is_finite() && max > 0.0 && ramp.is_finite() && ramp > 0.0) {
            return Err(Error::Usage(format!(
                "--carry-max and --carry-ramp must be positive, found {max} and {ramp}"
            )));
        }
        Ok(())
    }
}

/// An explicit goal as `--goal` gives it: comma-separated entries, spaces allowed.
pub fn parse_goal(text: &str) -> Result<Vec<f32>, Error> {
    text.split(',')
        .map(|v| v.trim().parse::<f32>())
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| Error::Usage(format!("--goal: {e}")))
}

/// The classes a demo builds: all of the world's, or one.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ClassChoice {
    All,
    One(SemanticClass),
}

impl ClassChoice {
    /// The classes with `n_blocks` blocks.
    pub fn classes(&self, n_blocks: usize) -> Vec<SemanticClass> {
        match self {
            ClassChoice::All => goals::classes_for(n_blocks),
            ClassChoice::One(c) => vec![*c],
        }
    }
}

impl std::str::FromStr for ClassChoice {
    type Err = String;
    /// `all`, or a class name (C1 ... S5).
    fn from_str(s: &str) -> Result<ClassChoice, String> {
        if s == "all" {
            return Ok(ClassChoice::All);
        }
        s.parse::<SemanticClass>()
            .map(ClassChoice::One)
            .map_err(|_| {
                let names: Vec<&str> = SemanticClass::ALL.iter().map(|c| c.name()).collect();
                format!("unknown class '{s}' ({}, or all)", names.join(", "))
            })
    }
}

/// Success counts of one class in a demo.
#[derive(Clone, Debug, PartialEq)]
pub struct ClassTally {
    pub class: String,
    pub episodes: usize,
    pub success_last_step: usize,
    pub success_ever: usize,
    /// Episodes the builder could make no plan for (every episode of the random policy, which
    /// makes none).
    pub plan_failures: usize,
}

/// Runs the scripted builder and writes every episode to `writer`; `progress` is told the
/// episodes done and in all after each.
pub fn run_demo<W: Write + Seek>(
    opts: &DemoOptions,
    writer: &mut TraceWriter<W>,
    mut progress: impl FnMut(usize, usize),
) -> Result<Vec<ClassTally>, Error> {
    let layout = GoalLayout::new(opts.world.n_blocks)?;
    let mut seeds = vec![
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
        // The stream that drives the hand: the builder's plans, or the random actions.
        match opts.policy {
            DemoPolicy::Scripted => pb::NamedSeed {
                name: "plan".into(),
                seed: Rng::derive_seed(opts.seed, "plan", 0),
            },
            DemoPolicy::Random => pb::NamedSeed {
                name: "actions".into(),
                seed: Rng::derive_seed(opts.seed, "actions", 0),
            },
        },
    ];
    let classes: Vec<&str> = opts.classes.iter().map(|c| c.name()).collect();
    let config_json = match opts.policy {
        // The scripted demo's configuration as it always was: its traces keep their bytes.
        DemoPolicy::Scripted => serde_json::json!({
            "command": "demo",
            "strategy": opts.strategy.name(),
            "carry_max_action": opts.carry_max_action,
            "carry_ramp_per_step": opts.carry_ramp_per_step,
            "episodes_per_class": opts.episodes,
            "classes": classes,
            "goal": opts.goal,
        }),
        DemoPolicy::Random => serde_json::json!({
            "command": "demo",
            "policy": "random",
            "episodes_per_class": opts.episodes,
            "classes": classes,
            "goal": opts.goal,
        }),
    }
    .to_string();
    if opts.policy == DemoPolicy::Random {
        seeds.push(pb::NamedSeed {
            name: "actions".into(),
            seed: Rng::derive_seed(opts.seed, "actions", 0),
        });
    }
    writer
        .write_header(&run_header(
            &opts.world,
            GoalKind::Semantic,
            opts.seed,
            seeds,
            config_json,
            &opts.command,
        ))
        .map_err(Error::TraceFile)?;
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
            continues: None,
            policy: match opts.policy {
                DemoPolicy::Scripted => format!("scripted:{}", opts.strategy.name()),
                DemoPolicy::Random => "random".into(),
            },
            epoch: 0,
            steps: EPISODE_STEPS,
        };
        let mut actions = Rng::derive(opts.seed, "actions", episode_id);
        let mut plan_rng = Rng::derive(opts.seed, "plan", episode_id);
        let mut builder: Option<Builder> = None;
        let mut plan_failed = false;
        let strategy = opts.strategy;
        let random = opts.policy == DemoPolicy::Random;
        let mut policy = |world: &World| -> [f32; 4] {
            if random {
                return crate::analysis::baseline::random_action(&mut actions);
            }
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
            return Err(Error::TraceFile(e));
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
        tally.plan_failures += (plan_failed || random) as usize;
        progress(episode_id as usize + 1, total);
    }
    Ok(tallies)
}

/// Runs the demo into a new trace file at `out` and finishes it.
pub fn demo(
    opts: &DemoOptions,
    out: &Path,
    progress: &dyn Progress,
) -> Result<Vec<ClassTally>, Error> {
    let mut writer = TraceWriter::create(out).map_err(Error::TraceFile)?;
    let result = run_demo(opts, &mut writer, |done, total| {
        if done == 1 {
            progress.begin("building", Some(total as u64));
        }
        progress.advance(1);
    });
    progress.end();
    let named = |source| Error::TraceWrite {
        path: out.to_path_buf(),
        source,
    };
    let tallies = result.map_err(|e| match e {
        Error::TraceFile(source) => named(source),
        e => e,
    })?;
    writer.finish().map_err(named)?;
    Ok(tallies)
}

/// The per-class table `autotelic demo` prints: episodes, last-step and any-step success, and
/// the plans that could be made.
pub fn render_tallies(tallies: &[ClassTally]) -> String {
    let mut s = format!(
        "{:8} {:>8} {:>10} {:>10} {:>6}\n",
        "class", "episodes", "last-step", "ever", "plans"
    );
    for t in tallies {
        let sr = t.success_last_step as f64 / t.episodes.max(1) as f64;
        let ever = t.success_ever as f64 / t.episodes.max(1) as f64;
        s += &format!(
            "{:8} {:>8} {:>10.3} {:>10.3} {:>6}\n",
            t.class,
            t.episodes,
            sr,
            ever,
            t.episodes - t.plan_failures
        );
    }
    s
}
