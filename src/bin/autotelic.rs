//! `autotelic`: the world, the scripted builder and the benchmarks.
//! `main` alone maps errors to exit codes: 0 success, 1 error, 2 usage.

use std::path::PathBuf;
use std::process::ExitCode;

use autotelic::app::{self, DemoOptions};
use autotelic::sim::demo::Strategy;
use autotelic::sim::goals::{classes_for, SemanticClass};
use autotelic::say;
use autotelic::trace::TraceWriter;
use autotelic::sim::world::WorldConfig;
use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "autotelic",
    version,
    about = "Object-centred autotelic agents in a deterministic rapier3d block world.",
    long_about = "Object-centred autotelic agents in a deterministic rapier3d block world.\n\n\
    Every command is deterministic: the same seed and binary give the same bytes.\n\
    Traces are MCAP files (protobuf messages, zstd chunks) that `autotelic-report` replays bit for bit.\n\n\
    Examples:\n  autotelic demo --class S4 --episodes 24 --seed 7 --out demo.mcap\n  autotelic demo --class all --strategy top-first --out top-first.mcap\n  autotelic bench world\n  autotelic bench replay fixtures/s5-bottom-up.mcap\n\n\
    Exit codes: 0 success, 1 error, 2 usage."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the scripted pick-and-place builder on sampled goals of evaluation classes and write a trace.
    ///
    /// The builder plans a layout that realises the goal with margins, then picks and places blocks
    /// through the 4-D action interface an agent has. Prints per-class success (last step and any step).
    Demo {
        /// Evaluation class (C1, C2, C3, S2, S3, S2&S2, S2&S3, P3, P3&S2, S4, S5) or `all`.
        #[arg(long, default_value = "all")]
        class: String,
        /// An explicit semantic goal instead: comma-separated +1/-1 entries (30 for 5 blocks).
        #[arg(long, allow_hyphen_values = true)]
        goal: Option<String>,
        /// Episodes (sampled goals) per class.
        #[arg(long, default_value_t = 24)]
        episodes: usize,
        /// Run seed: goals, resets and plans all derive from it.
        #[arg(long, default_value_t = 7)]
        seed: u64,
        /// bottom-up (every block onto its final support) or top-first (stack tops built first, then carried).
        #[arg(long, default_value = "bottom-up")]
        strategy: String,
        /// Number of blocks, 2..=6.
        #[arg(long, default_value_t = 5)]
        n_blocks: usize,
        /// Carrying a stack: the largest action (x 0.05 m per step).
        #[arg(long, default_value_t = autotelic::sim::demo::CARRY_MAX_ACTION)]
        carry_max: f32,
        /// Carrying a stack: the largest change of the action per step (the acceleration).
        #[arg(long, default_value_t = autotelic::sim::demo::CARRY_RAMP_PER_STEP)]
        carry_ramp: f32,
        /// Output trace.
        #[arg(long, default_value = "demo.mcap")]
        out: PathBuf,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
    },
    /// Train a SAC + MC-HER agent (semantic or continuous goals) and write its trace.
    ///
    /// Writes OUT/trace.mcap (run header, every evaluation episode in full, a sample of training
    /// episodes, per-epoch metrics with the curriculum state), OUT/checkpoint.safetensors (the
    /// whole learner after the last epoch), OUT/config.toml (the configuration used) and
    /// OUT/metrics.csv (per-epoch success rates). Every evaluation episode replays bit-exactly
    /// in `autotelic-report OUT/trace.mcap`.
    ///
    /// A run stopped at any moment (Ctrl-C, a kill, a crash) continues with
    /// `autotelic train --resume OUT`: from the last checkpoint, with the trace cut back to it,
    /// giving the same bytes as a run never stopped.
    ///
    /// Examples:
    ///   autotelic train --config configs/s-rn.toml --seed 0 --out runs/s-rn-0
    ///   autotelic train --config configs/c-gn.toml --workers 2 --out runs/c-gn-0
    ///   autotelic train --resume runs/s-rn-0 --epochs 200
    Train {
        /// TOML configuration (see configs/); defaults to the paper's schedule for RN.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Run seed: every random stream derives from it.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Output directory.
        #[arg(long, default_value = "runs/train")]
        out: PathBuf,
        /// Override: architecture (flat, rn, gn).
        #[arg(long)]
        arch: Option<String>,
        /// Override: epochs.
        #[arg(long)]
        epochs: Option<u32>,
        /// Override: cycles per epoch.
        #[arg(long)]
        cycles: Option<u32>,
        /// Override: updates per cycle.
        #[arg(long)]
        updates: Option<u32>,
        /// Override: evaluation goals per class.
        #[arg(long)]
        eval_goals: Option<usize>,
        /// Override: blocks.
        #[arg(long)]
        n_blocks: Option<usize>,
        /// Override: worker threads (gradients summed over them before each step).
        #[arg(long)]
        workers: Option<usize>,
        /// Continue the run in this directory from its checkpoint (with --epochs: up to that
        /// many epochs in all); no other option applies.
        #[arg(long, value_name = "DIR", conflicts_with_all = ["config", "out", "seed", "arch", "cycles", "updates", "eval_goals", "n_blocks", "workers"])]
        resume: Option<PathBuf>,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
    },
    /// Measure throughput; the last line printed is `NAME VALUE UNIT`.
    Bench {
        #[command(subcommand)]
        what: Bench,
    },
    /// Print every architecture's actor and critic parameter counts as a Markdown table.
    ///
    /// Five blocks; Flat, RN, GN, IN and DS under the width settings of the reference: semantic
    /// goals with block positions on the edges and node width 2x (the PyTorch peer's), semantic
    /// with all 15 block features and 3x (the paper's semantic runs), continuous goals with
    /// positions and 2x; each with and without matched capacity (RN a second edge MLP, DS a
    /// second node MLP, Flat a third hidden layer) and pooling with attention or a sum. A `-`
    /// marks a setting the architecture does not depend on.
    Nets,
}

#[derive(Subcommand)]
enum Bench {
    /// Control steps per second, 5 blocks, one thread, random actions, reset every 200 steps.
    World {
        #[arg(long, default_value_t = 100_000)]
        steps: u64,
        #[arg(long, default_value_t = 5)]
        n_blocks: usize,
        /// Repetitions; the median is reported.
        #[arg(long, default_value_t = 3)]
        repeat: usize,
    },
    /// Verified steps per second replaying a trace on one thread.
    Replay { trace: PathBuf },
    /// SAC updates per second (batch 256: actor, twin critics, targets, Adam; one thread) and
    /// batch-1 actor forward passes per second, 5 blocks, for each architecture.
    ///
    /// The PyTorch peer (`gnn_sac_update.py`) measures the same with position-only edges and
    /// node width 2x, the defaults here; `--edge-features all --node-factor 3` gives the
    /// paper's semantic networks.
    Sac {
        /// Architectures, comma-separated.
        #[arg(long, default_value = "gn,rn,flat", value_delimiter = ',')]
        arch: Vec<String>,
        /// positions (3 values per block on the edges) or all (15).
        #[arg(long, default_value = "positions")]
        edge_features: String,
        /// NN_node output width as a multiple of its input (2 or 3).
        #[arg(long, default_value_t = 2)]
        node_factor: usize,
        /// semantic or continuous goals.
        #[arg(long, default_value = "semantic")]
        goal_kind: String,
        /// attention or sum.
        #[arg(long, default_value = "attention")]
        pooling: String,
        /// Seconds timed per figure.
        #[arg(long, default_value_t = 5.0)]
        seconds: f64,
    },
    /// Control steps per second of policy rollouts (the world and a batch-1 actor forward
    /// each step, deterministic policy), 5 blocks, for each architecture.
    Rollout {
        /// Architectures, comma-separated.
        #[arg(long, default_value = "gn,rn,flat", value_delimiter = ',')]
        arch: Vec<String>,
        /// Episodes of 200 steps per architecture.
        #[arg(long, default_value_t = 10)]
        episodes: u32,
    },
    /// Success per evaluation class of uniform random actions (the floor of a learning curve).
    ///
    /// Semantic goals: the evaluation classes C1 ... S5 (2..=6 blocks). Continuous goals: the
    /// classes no stack, S~2 ... (1..=6 blocks), targets drawn as in training's evaluation.
    RandomPolicy {
        /// Goals per class, each run once from a fresh non-stacked reset.
        #[arg(long, default_value_t = 24)]
        goals: usize,
        #[arg(long, default_value_t = 5)]
        n_blocks: usize,
        /// `semantic` or `continuous`.
        #[arg(long, default_value = "semantic")]
        goal_kind: String,
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
}

/// The default world with `n_blocks` blocks for semantic goals, or the usage error. (One
/// block has no semantic entries: it is a training world for continuous goals only.)
fn world_with(n_blocks: usize) -> Result<WorldConfig, ExitCode> {
    if !(2..=6).contains(&n_blocks) {
        return Err(usage(format!(
            "number of blocks {n_blocks} is outside 2..=6 (semantic goals relate pairs of blocks)"
        )));
    }
    continuous_world_with(n_blocks)
}

/// The default world with `n_blocks` blocks for continuous goals (1..=6: a target per block).
fn continuous_world_with(n_blocks: usize) -> Result<WorldConfig, ExitCode> {
    let config = WorldConfig {
        n_blocks,
        ..WorldConfig::default()
    };
    config
        .validate()
        .map(|_| config)
        .map_err(|e| usage(e.to_string()))
}

fn usage(msg: String) -> ExitCode {
    eprintln!("autotelic: {msg}");
    ExitCode::from(2)
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let code = if e.use_stderr() { 2 } else { 0 };
            let _ = e.print();
            return ExitCode::from(code);
        }
    };
    match cli.command {
        Command::Demo {
            class,
            goal,
            episodes,
            seed,
            strategy,
            n_blocks,
            carry_max,
            carry_ramp,
            out,
            quiet,
        } => {
            if !(carry_max.is_finite()
                && carry_max > 0.0
                && carry_ramp.is_finite()
                && carry_ramp > 0.0)
            {
                return usage(format!("--carry-max and --carry-ramp must be positive, found {carry_max} and {carry_ramp}"));
            }
            let Some(strategy) = Strategy::from_name(&strategy) else {
                return usage(format!(
                    "unknown strategy '{strategy}' (bottom-up or top-first)"
                ));
            };
            let world = match world_with(n_blocks) {
                Ok(c) => c,
                Err(code) => return code,
            };
            let classes = if class == "all" {
                classes_for(n_blocks)
            } else {
                match SemanticClass::from_name(&class) {
                    Some(c) => vec![c],
                    None => return usage(format!("unknown class '{class}'")),
                }
            };
            let goal = match goal {
                None => None,
                Some(s) => match s
                    .split(',')
                    .map(|v| v.trim().parse::<f32>())
                    .collect::<Result<Vec<_>, _>>()
                {
                    Ok(g) => Some(g),
                    Err(e) => return usage(format!("--goal: {e}")),
                },
            };
            // args_os: std::env::args panics on an argument that is not UTF-8 (an odd --out
            // path); the recorded command line is for provenance, so lossy is fine.
            let command = std::env::args_os()
                .skip(1)
                .map(|a| a.to_string_lossy().into_owned())
                .collect::<Vec<_>>()
                .join(" ");
            let opts = DemoOptions {
                classes,
                goal,
                episodes,
                seed,
                strategy,
                carry_max_action: carry_max,
                carry_ramp_per_step: carry_ramp,
                world,
                command: format!("autotelic {command}"),
            };
            let mut writer = match TraceWriter::create(&out) {
                Ok(w) => w,
                Err(e) => {
                    eprintln!("autotelic: {e}");
                    return ExitCode::from(1);
                }
            };
            let bar = if quiet {
                indicatif::ProgressBar::hidden()
            } else {
                indicatif::ProgressBar::new(0)
            };
            bar.set_style(
                indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} episodes {elapsed}")
                    .expect("template"),
            );
            let result = app::run_demo(&opts, &mut writer, |done, total| {
                bar.set_length(total as u64);
                bar.set_position(done as u64);
            });
            bar.finish_and_clear();
            let tallies = match result.and_then(|t| writer.finish().map(|_| t).map_err(Into::into))
            {
                Ok(t) => t,
                Err(e) => {
                    eprintln!("autotelic: {}: {e}", out.display());
                    return ExitCode::from(1);
                }
            };
            say!(
                "{:8} {:>8} {:>10} {:>10} {:>6}",
                "class",
                "episodes",
                "last-step",
                "ever",
                "plans"
            );
            for t in &tallies {
                let sr = t.success_last_step as f64 / t.episodes.max(1) as f64;
                let ever = t.success_ever as f64 / t.episodes.max(1) as f64;
                say!(
                    "{:8} {:>8} {:>10.3} {:>10.3} {:>6}",
                    t.class,
                    t.episodes,
                    sr,
                    ever,
                    t.episodes - t.plan_failures
                );
            }
            say!("wrote {}", out.display());
            ExitCode::SUCCESS
        }
        Command::Train {
            config,
            seed,
            out,
            arch,
            epochs,
            cycles,
            updates,
            eval_goals,
            n_blocks,
            workers,
            resume,
            quiet,
        } => {
            if let Some(dir) = resume {
                let mut bar = TrainBar::new(quiet);
                return match autotelic::learn::train::session::resume(&dir, epochs, &mut bar) {
                    Ok(()) => {
                        bar.finish();
                        say!("wrote {}", dir.join("trace.mcap").display());
                        ExitCode::SUCCESS
                    }
                    Err(e) => {
                        eprintln!("autotelic: {e}");
                        ExitCode::from(1)
                    }
                };
            }
            let mut cfg = match &config {
                None => autotelic::learn::train::config::TrainConfig::default(),
                Some(path) => {
                    let text = match std::fs::read_to_string(path) {
                        Ok(t) => t,
                        Err(e) => {
                            eprintln!("autotelic: {}: {e}", path.display());
                            return ExitCode::from(1);
                        }
                    };
                    match autotelic::learn::train::config::TrainConfig::from_toml(
                        &text,
                        &path.display().to_string(),
                    ) {
                        Ok(c) => c,
                        Err(e) => {
                            eprintln!("autotelic: {e}");
                            return ExitCode::from(1);
                        }
                    }
                }
            };
            if let Some(v) = arch {
                cfg.arch = v;
            }
            if let Some(v) = epochs {
                cfg.epochs = v;
            }
            if let Some(v) = cycles {
                cfg.cycles_per_epoch = v;
            }
            if let Some(v) = updates {
                cfg.updates_per_cycle = v;
            }
            if let Some(v) = eval_goals {
                cfg.eval_goals_per_class = v;
            }
            if let Some(v) = n_blocks {
                cfg.n_blocks = v;
            }
            if let Some(v) = workers {
                cfg.workers = v;
            }
            if let Err(e) = cfg.validate("command line") {
                return usage(e.to_string());
            }
            let command = std::env::args_os()
                .map(|a| a.to_string_lossy().into_owned())
                .collect::<Vec<_>>()
                .join(" ");
            let mut bar = TrainBar::new(quiet);
            match autotelic::learn::train::session::start(cfg, seed, &out, &command, &mut bar) {
                Ok(()) => {
                    bar.finish();
                    say!("wrote {}", out.join("trace.mcap").display());
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("autotelic: {}: {e}", out.display());
                    ExitCode::from(1)
                }
            }
        }
        Command::Bench {
            what:
                Bench::World {
                    steps,
                    n_blocks,
                    repeat,
                },
        } => {
            let config = match world_with(n_blocks) {
                Ok(c) => c,
                Err(code) => return code,
            };
            let mut runs = Vec::new();
            for r in 0..repeat.max(1) {
                match app::bench_world(&config, steps, r as u64) {
                    Ok(v) => {
                        say!("# run {r}: {v:.0} control steps/s");
                        runs.push(v);
                    }
                    Err(e) => {
                        eprintln!("autotelic: {e}");
                        return ExitCode::from(1);
                    }
                }
            }
            runs.sort_by(f64::total_cmp);
            say!(
                "world_steps_per_sec {:.0} control_steps/s",
                runs[runs.len() / 2]
            );
            ExitCode::SUCCESS
        }
        Command::Bench {
            what:
                Bench::RandomPolicy {
                    goals,
                    n_blocks,
                    goal_kind,
                    seed,
                },
        } => {
            let goal_kind: autotelic::sim::goals::GoalKind = match goal_kind.parse() {
                Ok(k) => k,
                Err(e) => return usage(format!("--goal-kind: {e}")),
            };
            let config = if goal_kind == autotelic::sim::goals::GoalKind::Continuous {
                continuous_world_with(n_blocks)
            } else {
                world_with(n_blocks)
            };
            let config = match config {
                Ok(c) => c,
                Err(code) => return code,
            };
            match app::random_policy_success(&config, goal_kind, goals, seed) {
                Ok(rates) => {
                    say!(
                        "# class    success  final reward ({})",
                        if goal_kind == autotelic::sim::goals::GoalKind::Continuous {
                            "blocks placed"
                        } else {
                            "blocks whose entries match"
                        }
                    );
                    for (class, r, reward) in &rates {
                        say!("{class:8} {r:.3}  {reward:.2}");
                    }
                    let global =
                        rates.iter().map(|(_, r, _)| r).sum::<f64>() / rates.len().max(1) as f64;
                    say!("random_policy_global_sr {global:.3} success_rate");
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("autotelic: {e}");
                    ExitCode::from(1)
                }
            }
        }
        Command::Bench {
            what:
                Bench::Sac {
                    arch,
                    edge_features,
                    node_factor,
                    goal_kind,
                    pooling,
                    seconds,
                },
        } => {
            use autotelic::learn::agent::{Arch, Dims, EdgeFeatures, Pooling};
            let edge_features = match edge_features.as_str() {
                "positions" => EdgeFeatures::Positions,
                "all" => EdgeFeatures::All,
                other => return usage(format!("--edge-features {other}: positions or all")),
            };
            let goal_kind: autotelic::sim::goals::GoalKind = match goal_kind.parse() {
                Ok(k) => k,
                Err(e) => return usage(format!("--goal-kind: {e}")),
            };
            let pooling: Pooling = match pooling.parse() {
                Ok(p) => p,
                Err(e) => return usage(format!("--pooling: {e}")),
            };
            if !(2..=3).contains(&node_factor) {
                return usage(format!("--node-factor {node_factor}: 2 or 3"));
            }
            let dims = Dims {
                goal_kind,
                edge_features,
                node_factor,
                ..Dims::semantic(5)
            };
            say!("# matmul kernel {}", autotelic::learn::nn::matmul_kernel());
            for name in &arch {
                let a: Arch = match name.parse() {
                    Ok(a) => a,
                    Err(e) => return usage(format!("--arch: {e}")),
                };
                let (pa, pc) = autotelic::learn::agent::param_counts(a, dims, pooling);
                say!("# {}: actor {pa} / critic {pc} parameters", a.name());
                let ups = autotelic::learn::agent::bench_sac_updates_with(a, dims, pooling, seconds);
                say!("sac_updates_per_sec_{} {ups:.2} updates/s", a.name());
                let fps = autotelic::learn::agent::bench_actor_forward(a, dims, pooling, seconds.min(2.0));
                say!("actor_forward_per_sec_{} {fps:.0} forwards/s", a.name());
            }
            ExitCode::SUCCESS
        }
        Command::Bench {
            what: Bench::Rollout { arch, episodes },
        } => {
            for name in &arch {
                let a: autotelic::learn::agent::Arch = match name.parse() {
                    Ok(a) => a,
                    Err(e) => return usage(format!("--arch: {e}")),
                };
                match app::bench_rollout(a, episodes) {
                    Ok(v) => say!("rollout_steps_per_sec_{} {v:.0} control_steps/s", a.name()),
                    Err(e) => {
                        eprintln!("autotelic: {e}");
                        return ExitCode::from(1);
                    }
                }
            }
            ExitCode::SUCCESS
        }
        Command::Bench {
            what: Bench::Replay { trace },
        } => match app::bench_replay(&trace) {
            Ok((v, steps)) => {
                say!("# {steps} verified steps");
                say!("replay_steps_per_sec {v:.0} verified_steps/s");
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("autotelic: {}: {e}", trace.display());
                ExitCode::from(1)
            }
        },
        Command::Nets => {
            say!("{}", autotelic::learn::agent::parameter_table().trim_end());
            ExitCode::SUCCESS
        }
    }
}

/// The progress bar of `autotelic train`: epoch, last success rates, throughput.
struct TrainBar {
    bar: indicatif::ProgressBar,
    quiet: bool,
    epochs: u32,
    last: String,
}

impl TrainBar {
    fn new(quiet: bool) -> TrainBar {
        let bar = if quiet {
            indicatif::ProgressBar::hidden()
        } else {
            indicatif::ProgressBar::new(0)
        };
        bar.set_style(
            indicatif::ProgressStyle::with_template("{bar:30} epoch {msg} {elapsed}/{eta}")
                .expect("template"),
        );
        TrainBar {
            bar,
            quiet,
            epochs: 0,
            last: "-".into(),
        }
    }

    fn finish(&self) {
        self.bar.finish_and_clear();
    }
}

impl autotelic::learn::train::session::Progress for TrainBar {
    fn begin(&mut self, done: u32, epochs: u32, cycles: u32) {
        self.epochs = epochs;
        self.bar
            .set_length(u64::from(epochs.saturating_sub(done)) * u64::from(cycles));
        self.bar
            .set_message(format!("{}/{} SR -", done + 1, epochs));
    }

    fn cycle(&mut self) {
        self.bar.inc(1);
    }

    fn epoch(&mut self, r: &autotelic::learn::train::run::EpochReport) {
        if let Some(g) = r.global_success_rate {
            let best = r
                .class_rates
                .iter()
                .filter(|(_, v)| *v > 0.0)
                .map(|(c, v)| format!("{c} {v:.2}"))
                .collect::<Vec<_>>()
                .join(" ");
            self.last = format!("{g:.3} [{best}]");
        }
        let msg = format!(
            "{}/{} SR {} | {:.0} steps/s {:.1} updates/s",
            r.epoch + 1,
            self.epochs,
            self.last,
            r.env_steps_per_sec,
            r.updates_per_sec
        );
        self.bar.set_message(msg.clone());
        if self.quiet {
            say!(
                "epoch {} SR {} critic {:.4} policy {:.4} alpha {:.3} | {:.0} rollout steps/s, {:.2} updates/s",
                r.epoch,
                self.last,
                r.critic_loss,
                r.policy_loss,
                r.alpha,
                r.env_steps_per_sec,
                r.updates_per_sec
            );
        }
    }
}
