//! `autotelic`: the world, the scripted builder and the benchmarks.
//! `main` alone maps errors to exit codes: 0 success, 1 error, 2 usage.

use std::path::PathBuf;
use std::process::ExitCode;

use autotelic::app::{self, DemoOptions};
use autotelic::demo::Strategy;
use autotelic::goals::{classes_for, SemanticClass};
use autotelic::say;
use autotelic::trace::TraceWriter;
use autotelic::world::WorldConfig;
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
        #[arg(long, default_value_t = autotelic::demo::CARRY_MAX_ACTION)]
        carry_max: f32,
        /// Carrying a stack: the largest change of the action per step (the acceleration).
        #[arg(long, default_value_t = autotelic::demo::CARRY_RAMP_PER_STEP)]
        carry_ramp: f32,
        /// Output trace.
        #[arg(long, default_value = "demo.mcap")]
        out: PathBuf,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
    },
    /// Train a SAC + MC-HER agent on semantic goals and write its trace.
    ///
    /// Writes OUT/trace.mcap (run header, every evaluation episode in full, a sample of training
    /// episodes, per-epoch metrics), OUT/config.toml (the configuration used) and
    /// OUT/metrics.csv (per-epoch success rates). Every evaluation episode replays bit-exactly
    /// in `autotelic-report OUT/trace.mcap`.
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
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
    },
    /// Measure throughput; the last line printed is `NAME VALUE UNIT`.
    Bench {
        #[command(subcommand)]
        what: Bench,
    },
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
    /// Success per evaluation class of uniform random actions (the floor of a learning curve).
    RandomPolicy {
        #[arg(long, default_value_t = 24)]
        goals: usize,
        #[arg(long, default_value_t = 5)]
        n_blocks: usize,
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
}

/// The default world with `n_blocks` blocks, or the usage error.
fn world_with(n_blocks: usize) -> Result<WorldConfig, ExitCode> {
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
            quiet,
        } => {
            let mut cfg = match &config {
                None => autotelic::train::config::TrainConfig::default(),
                Some(path) => {
                    let text = match std::fs::read_to_string(path) {
                        Ok(t) => t,
                        Err(e) => {
                            eprintln!("autotelic: {}: {e}", path.display());
                            return ExitCode::from(1);
                        }
                    };
                    match autotelic::train::config::TrainConfig::from_toml(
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
            if let Err(e) = cfg.validate("command line") {
                return usage(e.to_string());
            }
            match train(cfg, seed, &out, quiet) {
                Ok(()) => ExitCode::SUCCESS,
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
                    seed,
                },
        } => {
            let config = match world_with(n_blocks) {
                Ok(c) => c,
                Err(code) => return code,
            };
            match app::random_policy_success(&config, goals, seed) {
                Ok(rates) => {
                    for (class, r) in &rates {
                        say!("{class:8} {r:.3}");
                    }
                    let global =
                        rates.iter().map(|(_, r)| r).sum::<f64>() / rates.len().max(1) as f64;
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
    }
}

/// `autotelic train`: the loop of `autotelic::train::run` with a progress bar and the files.
fn train(
    cfg: autotelic::train::config::TrainConfig,
    seed: u64,
    out: &std::path::Path,
    quiet: bool,
) -> Result<(), Box<dyn std::error::Error>> {
    use autotelic::train::run::Trainer;
    std::fs::create_dir_all(out)?;
    std::fs::write(out.join("config.toml"), cfg.to_toml())?;
    let command = std::env::args_os()
        .map(|a| a.to_string_lossy().into_owned())
        .collect::<Vec<_>>()
        .join(" ");
    let mut trainer = Trainer::new(cfg.clone(), seed)?;
    let mut writer = TraceWriter::create(out.join("trace.mcap"))?;
    writer.write_header(&trainer.header(&command))?;
    let mut csv = String::from("epoch,global_success_rate");
    let classes = autotelic::goals::classes_for(cfg.n_blocks);
    for c in &classes {
        csv.push(',');
        csv.push_str(c.name());
    }
    csv.push_str(",critic_loss,policy_loss,train_episodes,discovered_goals\n");
    let total = u64::from(cfg.epochs) * u64::from(cfg.cycles_per_epoch);
    let bar = if quiet {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new(total)
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:30} epoch {msg} {elapsed}/{eta}")
            .expect("template"),
    );
    let mut last = String::from("-");
    for epoch in 0..cfg.epochs {
        bar.set_message(format!("{}/{} SR {last}", epoch + 1, cfg.epochs));
        let r = trainer.epoch(epoch, &mut writer, |_| bar.inc(1))?;
        if let Some(g) = r.global_success_rate {
            last = format!("{g:.3}");
        }
        bar.set_message(format!(
            "{}/{} SR {last} | {:.0} steps/s {:.1} updates/s",
            epoch + 1,
            cfg.epochs,
            r.env_steps_per_sec,
            r.updates_per_sec
        ));
        csv.push_str(&format!(
            "{},{}",
            r.epoch,
            r.global_success_rate
                .map(|g| g.to_string())
                .unwrap_or_default()
        ));
        for c in &classes {
            let v = r
                .class_rates
                .iter()
                .find(|(n, _)| n == c.name())
                .map(|(_, v)| v.to_string())
                .unwrap_or_default();
            csv.push_str(&format!(",{v}"));
        }
        csv.push_str(&format!(
            ",{},{},{},{}\n",
            r.critic_loss, r.policy_loss, r.train_episodes, r.discovered_goals
        ));
        std::fs::write(out.join("metrics.csv"), &csv)?;
        if quiet {
            say!(
                "epoch {} global SR {last} critic {:.4} policy {:.4}",
                r.epoch,
                r.critic_loss,
                r.policy_loss
            );
        }
    }
    bar.finish_and_clear();
    writer.finish()?;
    say!("wrote {}", out.join("trace.mcap").display());
    Ok(())
}
