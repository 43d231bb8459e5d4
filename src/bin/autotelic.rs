//! `autotelic`: the scripted builder, training and the benchmarks. Each subcommand is a small
//! function over a library call in `autotelic::app`; `main` alone turns the result into the
//! exit code (0 success, 1 error, 2 usage) through `app::exit_code`.

use std::path::PathBuf;
use std::process::ExitCode;

use autotelic::app::console::{self, Console, TrainBar};
use autotelic::app::demo::{ClassChoice, DemoOptions, DemoPolicy};
use autotelic::app::{self, bench, Completion, Error};
use autotelic::learn::agent::Arch;
use autotelic::sim::demo::{Strategy, CARRY_MAX_ACTION, CARRY_RAMP_PER_STEP};
use autotelic::sim::goals::GoalKind;
use autotelic::sim::world::{HandCommand, WorldConfig};
use clap::{Args, Parser, Subcommand};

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
    /// With `--policy random` the episodes take uniform random actions instead: the same goals,
    /// resets and actions as `autotelic bench random-policy`, as a trace the report replays.
    Demo(DemoArgs),
    /// Train a SAC + MC-HER agent (semantic or continuous goals) and write its trace.
    ///
    /// Writes OUT/trace.mcap (run header, every evaluation episode in full, a sample of training
    /// episodes, per-epoch metrics: losses, alpha, entropy, Q statistics, critic targets,
    /// gradient norms, buffer size, relabelled share, the shares of training episodes that end
    /// off the table, lift a block and hold a stack, the curriculum state),
    /// OUT/checkpoint.safetensors (the whole learner after the last epoch), OUT/config.toml (the
    /// configuration used), OUT/metrics.csv (the metrics as a table) and OUT/timing.csv (wall
    /// seconds and throughput per epoch, the one file not determined by the seed). Every
    /// evaluation episode replays bit-exactly in `autotelic-report OUT/trace.mcap`, whose
    /// report plots the signals and checks the run's health.
    ///
    /// A run stopped at any moment (Ctrl-C, a kill, a crash) continues with
    /// `autotelic train --resume OUT`: from the last checkpoint, with the trace cut back to it,
    /// giving the same bytes as a run never stopped.
    #[command(after_long_help = "Examples:\n  \
        autotelic train --config configs/s-rn.toml --seed 0 --out runs/s-rn-0\n  \
        autotelic train --config configs/c-gn.toml --workers 2 --out runs/c-gn-0\n  \
        autotelic train --resume runs/s-rn-0 --epochs 200")]
    Train(TrainArgs),
    /// Measure throughput; the last line printed is `NAME VALUE UNIT`.
    Bench {
        #[command(subcommand)]
        what: BenchCommand,
    },
    /// Print every architecture's actor and critic parameter counts as a Markdown table.
    ///
    /// Five blocks; Flat, RN, GN, IN and DS under the width settings of the reference: semantic
    /// goals with block positions on the edges and node width 2x (the PyTorch peer's), semantic
    /// with all 15 block features and 3x (the paper's semantic runs), continuous goals with
    /// positions and 2x; each pooling with attention or a sum, RN and DS with and without the
    /// stacked second MLP, Flat with 2 or 3 hidden layers, IN in the shared or the separate
    /// wiring. A `-` marks a setting the architecture does not depend on.
    Nets,
}

#[derive(Args)]
struct DemoArgs {
    /// Evaluation class (C1, C2, C3, S2, S3, S2&S2, S2&S3, P3, P3&S2, S4, S5) or `all`.
    #[arg(long, default_value = "all")]
    class: ClassChoice,
    /// An explicit semantic goal instead: comma-separated +1/-1 entries (30 for 5 blocks).
    #[arg(long, allow_hyphen_values = true)]
    goal: Option<String>,
    /// Episodes (sampled goals) per class.
    #[arg(long, default_value_t = 24)]
    episodes: usize,
    /// Run seed: goals, resets and plans all derive from it.
    #[arg(long, default_value_t = 7)]
    seed: u64,
    /// Who acts: `scripted` (the builder, by --strategy) or `random` (uniform random actions in
    /// [-1, 1]^4, the floor a trained agent is read against; `autotelic-report` replays its trace
    /// like any other).
    #[arg(long, default_value = "scripted")]
    policy: DemoPolicy,
    /// bottom-up (every block onto its final support) or top-first (stack tops built first, then carried).
    #[arg(long, default_value = "bottom-up")]
    strategy: Strategy,
    /// Number of blocks, 2..=6.
    #[arg(long, default_value_t = 5)]
    n_blocks: usize,
    /// Carrying a stack: the largest action (x 0.05 m per step).
    #[arg(long, default_value_t = CARRY_MAX_ACTION)]
    carry_max: f32,
    /// Carrying a stack: the largest change of the action per step (the acceleration).
    #[arg(long, default_value_t = CARRY_RAMP_PER_STEP)]
    carry_ramp: f32,
    /// How an action moves the hand: `relative` (to where the hand is, as Fetch) or
    /// `accumulated` (to the previous target, the world before the setting existed).
    #[arg(long, default_value = "relative")]
    hand_command: HandCommand,
    /// Output trace.
    #[arg(long, default_value = "demo.mcap")]
    out: PathBuf,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

#[derive(Args)]
struct TrainArgs {
    /// TOML configuration (see configs/); defaults to the paper's schedule for RN.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Run seed: every random stream derives from it.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output directory.
    #[arg(long, default_value = "runs/train")]
    out: PathBuf,
    #[command(flatten)]
    overrides: app::train::Overrides,
    /// Continue the run in this directory from its checkpoint (with --epochs: up to that
    /// many epochs in all); no other option applies.
    #[arg(long, value_name = "DIR", conflicts_with_all = ["config", "out", "seed", "arch", "cycles_per_epoch", "updates_per_cycle", "eval_goals_per_class", "n_blocks", "workers"])]
    resume: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

#[derive(Subcommand)]
enum BenchCommand {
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
    /// Verified steps per second replaying a trace on one thread, against stepping the same
    /// actions without checks (the ratio is what verification costs).
    ///
    /// Without TRACE: episodes of uniform random actions from seeded resets, `bench world`'s
    /// workload, recorded in memory first. The trace must replay (exit 1 otherwise).
    ///
    /// Stepping and replaying are timed episode by episode in turn, so that a machine whose
    /// speed drifts slows both alike; `replay_over_stepping` is the median of the runs'
    /// ratios. Then the world hash (the whole snapshot encoded and hashed, checked at every
    /// replayed step) is timed call by call against the step: `world_hash_us_per_step` and
    /// the ratio it alone allows.
    Replay {
        trace: Option<PathBuf>,
        /// Episodes of random actions, without TRACE.
        #[arg(long, default_value_t = 50)]
        random_episodes: u32,
        /// Runs of each; the medians are reported.
        #[arg(long, default_value_t = 3)]
        repeat: usize,
    },
    /// SAC updates per second (batch 256: actor, twin critics, targets, Adam; one thread) and
    /// batch-1 actor forward passes per second, 5 blocks, for each architecture.
    ///
    /// The PyTorch peer (`peers/sac_update.py`) measures the same with position-only edges and
    /// node width 2x, the defaults here; `--edge-features all --node-factor 3` gives the
    /// paper's semantic networks.
    ///
    /// Also: the matrix products' work per update (`2 m n k` each) and its rate over the whole
    /// update's time, against the rate of one 1024 x 1024 x 1024 product on the same core
    /// (`square_product_gflops_1024`): how near the update runs to what `gemm` gives here.
    Sac(bench::SacBench),
    /// Training throughput with each worker count: episodes and gradient batches per second
    /// of the same configuration's training cycles (no evaluation, the trace in memory).
    ///
    /// Each worker runs its episodes and computes one batch's gradients per synchronous update
    /// on a thread of its own, so W workers on W idle cores should give W times the figures of
    /// one. Example: autotelic bench train --config configs/s-rn.toml --workers 1,2
    ///
    /// Under `mpirun -n P` (the `mpi` feature), `--workers` counts each process's workers and
    /// the figures are the whole run's, with every rank's bytes sent and seconds in collective
    /// calls per update: mpirun -n 2 --bind-to core autotelic bench train --workers 1
    Train(bench::TrainBench),
    /// Control steps per second of policy rollouts (the world and a batch-1 actor forward
    /// each step, deterministic policy), 5 blocks, for each architecture.
    Rollout {
        /// Architectures, comma-separated.
        #[arg(long, default_value = "gn,rn,flat", value_delimiter = ',')]
        arch: Vec<Arch>,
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
        goal_kind: GoalKind,
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
}

/// The command line as given, for the trace's provenance. `args_os`: `std::env::args` panics
/// on an argument that is not UTF-8 (an odd `--out` path); lossy is fine for provenance.
fn command_line(skip: usize) -> String {
    std::env::args_os()
        .skip(skip)
        .map(|a| a.to_string_lossy().into_owned())
        .collect::<Vec<_>>()
        .join(" ")
}

fn demo(args: DemoArgs) -> Result<Completion, Error> {
    let world = WorldConfig {
        hand_command: args.hand_command,
        ..app::world_for(GoalKind::Semantic, args.n_blocks)?
    };
    let opts = DemoOptions {
        classes: args.class.classes(args.n_blocks),
        goal: args
            .goal
            .as_deref()
            .map(app::demo::parse_goal)
            .transpose()?,
        episodes: args.episodes,
        seed: args.seed,
        policy: args.policy,
        strategy: args.strategy,
        carry_max_action: args.carry_max,
        carry_ramp_per_step: args.carry_ramp,
        world,
        command: format!("autotelic {}", command_line(1)),
    };
    opts.check()?;
    let tallies = app::demo::demo(&opts, &args.out, &Console::new("autotelic", args.quiet))?;
    console::say(app::demo::render_tallies(&tallies).trim_end());
    console::say(&format!("wrote {}", args.out.display()));
    Ok(Completion::clean())
}

/// `autotelic train` under an MPI launcher (the `mpi` feature): this rank's share of the run.
/// A failing rank prints its error with its rank and stops every rank of the job with the
/// error's exit code.
#[cfg(feature = "mpi")]
fn train_on_ranks(
    args: &TrainArgs,
    runtime: &autotelic::learn::train::mpi::MpiRuntime,
) -> Result<Completion, Error> {
    let root = runtime.rank() == 0;
    let mut bar = TrainBar::new(args.quiet || !root);
    let command = command_line(0);
    let run = app::cluster::RankRun {
        config: args.config.as_deref(),
        overrides: &args.overrides,
        seed: args.seed,
        out: &args.out,
        resume: args.resume.as_deref(),
        command: &command,
    };
    let result = app::cluster::train(runtime, &run, &mut bar);
    bar.finish();
    let trace = app::cluster::end_rank(runtime, result)?;
    if root {
        console::say(&format!("wrote {}", trace.display()));
    }
    Ok(Completion::clean())
}

fn train(args: TrainArgs) -> Result<Completion, Error> {
    #[cfg(feature = "mpi")]
    if let Some(runtime) = app::cluster::launched()? {
        return train_on_ranks(&args, &runtime);
    }
    let mut bar = TrainBar::new(args.quiet);
    let trace = match &args.resume {
        Some(dir) => app::train::resume(dir, args.overrides.epochs, &mut bar)?,
        None => {
            let config = args.config.as_deref();
            let command = command_line(0);
            app::train::start(
                config,
                &args.overrides,
                args.seed,
                &args.out,
                &command,
                &mut bar,
            )?
        }
    };
    bar.finish();
    console::say(&format!("wrote {}", trace.display()));
    Ok(Completion::clean())
}

fn bench(what: BenchCommand) -> Result<Completion, Error> {
    let out = Console::new("autotelic", true);
    match what {
        BenchCommand::World {
            steps,
            n_blocks,
            repeat,
        } => bench::world(n_blocks, steps, repeat, &out).map(drop),
        BenchCommand::Replay {
            trace,
            random_episodes,
            repeat,
        } => bench::replay(trace.as_deref(), random_episodes, repeat, &out).map(drop),
        BenchCommand::Sac(opts) => bench::sac(&opts, &out),
        BenchCommand::Train(opts) => bench_train(&opts, &out),
        BenchCommand::Rollout { arch, episodes } => bench::rollout(&arch, episodes, &out),
        BenchCommand::RandomPolicy {
            goals,
            n_blocks,
            goal_kind,
            seed,
        } => bench::random_policy(goal_kind, n_blocks, goals, seed, &out).map(drop),
    }?;
    Ok(Completion::clean())
}

/// `bench train`, over every rank of the job when an MPI launcher started it (the `mpi`
/// feature).
fn bench_train(opts: &bench::TrainBench, out: &Console) -> Result<(), Error> {
    #[cfg(feature = "mpi")]
    if let Some(runtime) = app::cluster::launched()? {
        let result = bench::train_with(opts, out, &mut || Box::new(runtime.collective()));
        return app::cluster::end_rank(&runtime, result).map(drop);
    }
    bench::train(opts, out).map(drop)
}

fn nets() -> Result<Completion, Error> {
    console::say(autotelic::learn::agent::parameter_table().trim_end());
    Ok(Completion::clean())
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let _ = e.print();
            return ExitCode::from(if e.use_stderr() { 2 } else { 0 });
        }
    };
    let result = match cli.command {
        Command::Demo(args) => demo(args),
        Command::Train(args) => train(args),
        Command::Bench { what } => bench(what),
        Command::Nets => nets(),
    };
    console::print_error("autotelic", &result);
    ExitCode::from(app::exit_code(&result))
}
