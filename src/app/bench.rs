//! `autotelic bench`: throughput of the world, replay, SAC updates and policy rollouts, and the
//! random policy's success (the floor of a learning curve). Each command says its figures as
//! `NAME VALUE UNIT` lines (the last one the headline), details as `#` lines.

use std::path::{Path, PathBuf};
use std::time::Instant;

use super::{world_for, Error, Progress};
use crate::analysis::baseline::{random_action_episode, random_policy_success};
use crate::analysis::replay::{replay_episode_after, replay_in_order, world_config, VerifiedEnds};
use crate::learn::agent::{self, AnySac, Arch, Dims, EdgeFeatures, Pooling, SacConfig};
use crate::learn::train::collective::{Collective, SingleProcess};
use crate::learn::train::run::{NotWritten, Trainer};
use crate::sim::goals::{self, GoalKind, GoalLayout};
use crate::sim::rng::Rng;
use crate::sim::world::{ResetKind, World, WorldConfig};
use crate::trace::rollout::EPISODE_STEPS;
use crate::trace::{self, TraceWriter};

/// `bench world`: the median over `repeat` runs of [`world_steps_per_sec`].
pub fn world(
    n_blocks: usize,
    steps: u64,
    repeat: usize,
    progress: &dyn Progress,
) -> Result<f64, Error> {
    let config = world_for(GoalKind::Semantic, n_blocks)?;
    let mut runs = Vec::new();
    for r in 0..repeat.max(1) {
        let v = world_steps_per_sec(&config, steps, r as u64)?;
        progress.say(&format!("# run {r}: {v:.0} control steps/s"));
        runs.push(v);
    }
    runs.sort_by(f64::total_cmp);
    let median = runs[runs.len() / 2];
    progress.say(&format!("world_steps_per_sec {median:.0} control_steps/s"));
    Ok(median)
}

/// The figures of `bench replay`, medians of the runs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReplaySpeed {
    /// Control steps per second stepping the episodes' actions (restore, step, observe).
    pub stepping_steps_per_sec: f64,
    /// Verified steps per second replaying the same episodes (every step's world hash,
    /// observation, achieved goal and reward checked).
    pub replay_steps_per_sec: f64,
    /// The median over the runs of each run's stepping time over its replay time, the two
    /// timed episode by episode in turn.
    pub replay_over_stepping: f64,
    pub steps: u64,
}

/// `bench replay`: verified steps per second replaying the episodes of `trace` on one thread,
/// or without one `random_episodes` 200-step episodes of uniform random actions from seeded
/// resets (`bench world`'s workload) recorded in memory; against stepping the same actions
/// without checking anything, the two timed in turn episode by episode, `repeat` times
/// (medians). The ratio is what verification costs.
pub fn replay(
    trace: Option<&Path>,
    random_episodes: u32,
    repeat: usize,
    progress: &dyn Progress,
) -> Result<ReplaySpeed, Error> {
    let (config, episodes, source) = match trace {
        Some(path) => {
            // A trace it cannot read is an error here (exit 1), never data loss.
            let failed =
                |e: &dyn std::fmt::Display| Error::Failed(format!("{}: {e}", path.display()));
            let trace = trace::read_trace_file(path).map_err(|e| failed(&e))?;
            let config = world_config(&trace.header).map_err(|e| failed(&e))?;
            (config, trace.episodes, path.display().to_string())
        }
        None => {
            let config = WorldConfig::default();
            let episodes = random_action_episodes(&config, random_episodes.max(1), 11)?;
            let source = format!("{} episodes of random actions", episodes.len());
            (config, episodes, source)
        }
    };
    // Verified first, in order (a continued episode after the one it continues): the timed
    // loops below then restore only snapshots that a verified replay vouches for.
    let verdicts = replay_in_order(&config, &episodes);
    let mut ends = VerifiedEnds::default();
    verdicts.iter().for_each(|v| ends.record(v));
    if let Some(v) = verdicts.into_iter().find(|v| v.divergence.is_some()) {
        return Err(Error::Failed(format!(
            "bench replay: {source}: episode {} does not replay ({}); a benchmark needs a trace that does",
            v.episode_id,
            v.divergence.expect("found by it")
        )));
    }
    let repeat = repeat.max(1);
    let steps: u64 = episodes.iter().map(|ep| ep.steps.len() as u64).sum();
    progress.say(&format!("# {source}: {steps} steps, {repeat} runs of each"));
    let (mut stepping, mut replaying, mut ratios) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..repeat {
        // Episode by episode, stepped and then replayed: the two see the same state of a
        // machine whose speed drifts from second to second.
        let (mut stepping_secs, mut replay_secs) = (0.0, 0.0);
        for ep in &episodes {
            let start = Instant::now();
            step_recorded_actions(&config, std::slice::from_ref(ep))?;
            stepping_secs += start.elapsed().as_secs_f64();
            let start = Instant::now();
            std::hint::black_box(replay_episode_after(&config, ep, ends.of_predecessor(ep)));
            replay_secs += start.elapsed().as_secs_f64();
        }
        stepping.push(steps as f64 / stepping_secs);
        replaying.push(steps as f64 / replay_secs);
        ratios.push(stepping_secs / replay_secs);
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let speed = ReplaySpeed {
        stepping_steps_per_sec: median(&mut stepping),
        replay_steps_per_sec: median(&mut replaying),
        replay_over_stepping: median(&mut ratios),
        steps,
    };
    progress.say(&format!(
        "stepping_steps_per_sec {:.0} control_steps/s",
        speed.stepping_steps_per_sec
    ));
    progress.say(&format!(
        "replay_over_stepping {:.3} ratio",
        speed.replay_over_stepping
    ));
    progress.say(&format!(
        "replay_steps_per_sec {:.0} verified_steps/s",
        speed.replay_steps_per_sec
    ));
    // Where verification's cost goes: the world hash (the whole snapshot encoded, then
    // hashed) against the step it checks, each call timed on its own, once over the episodes.
    let (step_secs, hash_secs) = hash_cost(&episodes)?;
    let per_step = |secs: f64| secs / steps as f64 * 1e6;
    progress.say(&format!("step_us_per_step {:.2} us", per_step(step_secs)));
    progress.say(&format!(
        "world_hash_us_per_step {:.2} us",
        per_step(hash_secs)
    ));
    progress.say(&format!(
        "stepping_over_stepping_and_hashing {:.3} ratio",
        step_secs / (step_secs + hash_secs)
    ));
    Ok(speed)
}

/// Seconds in `World::step` and in `World::state_xxh3` (the snapshot encoded and hashed) over
/// every step of `episodes`, each call timed on its own.
fn hash_cost(episodes: &[trace::Episode]) -> Result<(f64, f64), Error> {
    let (mut step_secs, mut hash_secs) = (0.0, 0.0);
    for ep in episodes {
        let mut world = World::restore(&ep.start.initial_snapshot)?;
        for step in &ep.steps {
            let mut a = [0.0f32; 4];
            a.copy_from_slice(&step.action[..4]);
            let start = Instant::now();
            world.step(a);
            step_secs += start.elapsed().as_secs_f64();
            let start = Instant::now();
            std::hint::black_box(world.state_xxh3());
            hash_secs += start.elapsed().as_secs_f64();
        }
    }
    Ok((step_secs, hash_secs))
}

/// Every episode's recorded actions applied to its initial snapshot, with the observation
/// after each step (as `bench world` and rollouts compute it) and nothing checked.
fn step_recorded_actions(config: &WorldConfig, episodes: &[trace::Episode]) -> Result<(), Error> {
    let mut obs = vec![0.0; config.obs_len()];
    for ep in episodes {
        let mut world = World::restore(&ep.start.initial_snapshot)?;
        for step in &ep.steps {
            let mut a = [0.0f32; 4];
            a.copy_from_slice(&step.action[..4]);
            world.step(a);
            world.observation_into(&mut obs);
            std::hint::black_box(&obs);
        }
    }
    Ok(())
}

/// `n` episodes of uniform random actions, each from a semantic reset and towards a random
/// semantic goal, recorded as training records them (world hashes included).
fn random_action_episodes(
    config: &WorldConfig,
    n: u32,
    seed: u64,
) -> Result<Vec<trace::Episode>, Error> {
    let layout = GoalLayout::new(config.n_blocks)?;
    let mut goal_rng = Rng::derive(seed, "goals", 0);
    let mut out = Vec::new();
    for episode_id in 0..u64::from(n) {
        let goal = goals::random_semantic_goal(layout, &mut goal_rng);
        let (sink, _) = random_action_episode(
            config,
            seed,
            episode_id,
            GoalKind::Semantic,
            "",
            goal,
            EPISODE_STEPS,
        )?;
        out.push(trace::Episode {
            start: sink.start.expect("run_episode records a start"),
            steps: sink.steps,
            end: sink.end,
        });
    }
    Ok(out)
}

/// The network settings of `bench sac` (its command-line options).
#[derive(Clone, Debug, clap::Args)]
pub struct SacBench {
    /// Architectures, comma-separated.
    #[arg(long = "arch", default_value = "gn,rn,flat", value_delimiter = ',')]
    pub archs: Vec<Arch>,
    /// positions (3 values per block on the edges) or all (15).
    #[arg(long, default_value = "positions")]
    pub edge_features: EdgeFeatures,
    /// NN_node output width as a multiple of its input (2 or 3).
    #[arg(long, default_value_t = 2)]
    pub node_factor: usize,
    /// RN and DS stack a second edge or node MLP (the paper's agents; the PyTorch peer's
    /// `--stacked`). Without it, the peer's default single MLPs.
    #[arg(long)]
    pub stacked_mlp: bool,
    /// semantic or continuous goals.
    #[arg(long, default_value = "semantic")]
    pub goal_kind: GoalKind,
    /// attention or sum.
    #[arg(long, default_value = "attention")]
    pub pooling: Pooling,
    /// Seconds timed per figure.
    #[arg(long, default_value_t = 5.0)]
    pub seconds: f64,
}

/// `bench sac`: SAC updates per second and batch-1 actor forwards per second for each
/// architecture, 5 blocks, one thread.
pub fn sac(opts: &SacBench, progress: &dyn Progress) -> Result<(), Error> {
    if !(2..=3).contains(&opts.node_factor) {
        return Err(Error::Usage(format!(
            "--node-factor {}: 2 or 3",
            opts.node_factor
        )));
    }
    let dims = Dims {
        goal_kind: opts.goal_kind,
        edge_features: opts.edge_features,
        node_factor: opts.node_factor,
        stacked_mlp: opts.stacked_mlp,
        ..Dims::semantic(5)
    };
    progress.say(&format!(
        "# matmul kernel {}",
        crate::learn::nn::matmul_kernel()
    ));
    // The products' ceiling on this core, in the same run: a 1024 x 1024 x 1024 product.
    let ceiling = crate::learn::nn::square_product_flops_per_sec(1024, opts.seconds.min(2.0));
    progress.say(&format!(
        "square_product_gflops_1024 {:.1} GFLOP/s",
        ceiling / 1e9
    ));
    for &a in &opts.archs {
        let (pa, pc) = agent::param_counts(a, dims, opts.pooling);
        progress.say(&format!(
            "# {}: actor {pa} / critic {pc} parameters",
            a.name()
        ));
        let sac = agent::bench_sac_updates_with(a, dims, opts.pooling, opts.seconds);
        let ups = sac.updates_per_sec;
        progress.say(&format!(
            "sac_updates_per_sec_{} {ups:.2} updates/s",
            a.name()
        ));
        // The products' work over the whole update's time: how near the update runs to the
        // products' own ceiling on this core (below).
        let gflop = sac.product_flops_per_update / 1e9;
        progress.say(&format!(
            "sac_product_gflop_per_update_{} {gflop:.3} GFLOP",
            a.name()
        ));
        progress.say(&format!(
            "sac_product_gflops_{} {:.1} GFLOP/s",
            a.name(),
            gflop * ups
        ));
        let fps = agent::bench_actor_forward(a, dims, opts.pooling, opts.seconds.min(2.0));
        progress.say(&format!(
            "actor_forward_per_sec_{} {fps:.0} forwards/s",
            a.name()
        ));
    }
    Ok(())
}

/// The settings of `bench train` (its command-line options).
#[derive(Clone, Debug, clap::Args)]
pub struct TrainBench {
    /// TOML training configuration (see configs/); defaults to the paper's schedule for RN.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Override: architecture (flat, rn, gn, in, ds).
    #[arg(long)]
    pub arch: Option<Arch>,
    /// Worker counts, comma-separated, each timed with the same configuration.
    #[arg(long, default_value = "1,2", value_delimiter = ',')]
    pub workers: Vec<usize>,
    /// Training cycles per worker count; the first fills the buffers and is not timed.
    #[arg(long, default_value_t = 11)]
    pub cycles: u32,
    /// Each update's step (the workers' gradients summed, Adam, the replicas' copies) on the
    /// main thread, as before it ran on every worker's thread: the same bytes, for a
    /// before-and-after in one run.
    #[arg(long)]
    pub serial_step: bool,
}

/// Episodes and gradient batches per second of one worker count's training cycles.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrainThroughput {
    pub workers: usize,
    pub episodes_per_sec: f64,
    /// Gradients of a batch per second, summed over the workers: each synchronous update
    /// computes one per worker.
    pub batches_per_sec: f64,
    /// Share of the cycles' wall time (the untimed first one included) spent collecting
    /// (rollouts, storage, trace records); the rest is the updates.
    pub collect_share: f64,
}

/// `bench train`: training throughput of one configuration with each worker count (no
/// evaluation; the trace is written to memory), with the ratio of each count to the first.
pub fn train(opts: &TrainBench, progress: &dyn Progress) -> Result<Vec<TrainThroughput>, Error> {
    train_with(opts, progress, &mut || Box::new(SingleProcess))
}

/// [`train`] as one process of several (`collective()` gives each timed run its
/// operations): `--workers` counts each process's workers, the figures are the whole run's,
/// and rank 0 prints them with every rank's traffic per update (bytes it sent, seconds in
/// collective calls, waiting for the others included).
pub fn train_with(
    opts: &TrainBench,
    progress: &dyn Progress,
    collective: &mut dyn FnMut() -> Box<dyn Collective>,
) -> Result<Vec<TrainThroughput>, Error> {
    if opts.cycles < 2 {
        return Err(Error::Usage(format!(
            "--cycles {}: at least 2 (the first is not timed)",
            opts.cycles
        )));
    }
    let base = super::train::load_config(opts.config.as_deref())?;
    let mut out = Vec::new();
    let mut root = true;
    for &workers in &opts.workers {
        let mut config = base.clone();
        if let Some(arch) = opts.arch {
            config.arch = arch;
        }
        config.workers = workers;
        config.epochs = 1;
        config.cycles_per_epoch = opts.cycles;
        config.eval_every_epochs = 0;
        config
            .validate("bench train")
            .map_err(|e| Error::Usage(e.to_string()))?;
        let failed = |e: &dyn std::fmt::Display| Error::Failed(format!("bench train: {e}"));
        let mut trainer =
            Trainer::with_collective(config.clone(), 0, collective()).map_err(|e| failed(&e))?;
        trainer.parallel_step = !opts.serial_step;
        let processes = trainer.collective.size();
        root = trainer.is_root();
        let silent = super::Silent;
        let progress: &dyn Progress = if trainer.is_root() { progress } else { &silent };
        let mut writer =
            TraceWriter::new(std::io::Cursor::new(Vec::new())).map_err(|e| failed(&e))?;
        writer
            .write_header(&trainer.header("autotelic bench train"))
            .map_err(|e| failed(&e))?;
        let mut after_first = None;
        let on_cycle = |cycle| {
            if cycle == 1 {
                after_first = Some(Instant::now());
            }
        };
        let report = if trainer.is_root() {
            trainer.epoch(0, &mut writer, on_cycle)
        } else {
            trainer.epoch(0, &mut NotWritten, on_cycle)
        }
        .map_err(|e| failed(&e))?;
        let secs = after_first
            .expect("at least two cycles ran")
            .elapsed()
            .as_secs_f64();
        let timed = f64::from(opts.cycles - 1);
        let run_workers = (workers * processes) as f64;
        let episodes = timed * f64::from(config.episodes_per_cycle) * run_workers;
        let batches = timed * f64::from(config.updates_per_cycle) * run_workers;
        let t = TrainThroughput {
            workers,
            episodes_per_sec: episodes / secs,
            batches_per_sec: batches / secs,
            collect_share: report.collect_secs / (report.collect_secs + report.update_secs),
        };
        // Over every cycle, the first included: one update's gradient phase (each worker one
        // batch, in parallel) and its step, in milliseconds.
        let timing = trainer.update_timing;
        let updates = f64::from(opts.cycles * config.updates_per_cycle).max(1.0);
        progress.say(&format!(
            "# {} with {workers} worker(s){}: {} timed cycles in {secs:.2} s, {:.0}% of the cycles collecting",
            config.arch.name(),
            if opts.serial_step { ", serial step" } else { "" },
            opts.cycles - 1,
            100.0 * t.collect_share
        ));
        progress.say(&format!(
            "# {} with {workers} worker(s): per update {:.1} ms of gradients (one batch per worker, in parallel) and {:.2} ms of step",
            config.arch.name(),
            1e3 * timing.gradient_secs / updates,
            1e3 * timing.step_secs / updates
        ));
        // With several processes the names carry their count: p2_w1 is 2 processes of 1.
        let split = if processes > 1 {
            format!("p{processes}_w{workers}")
        } else {
            format!("w{workers}")
        };
        progress.say(&format!(
            "train_episodes_per_sec_{split} {:.2} episodes/s",
            t.episodes_per_sec
        ));
        progress.say(&format!(
            "train_batches_per_sec_{split} {:.2} batches/s",
            t.batches_per_sec
        ));
        if processes > 1 {
            let traffic = trainer.collective.traffic();
            // The chain of one update's gradients alone, the ranks in step (after a first,
            // untimed one): what the wire costs, without the waiting for a slower rank that
            // the figures below include.
            let (na, nc) = {
                let (ga, gc) = trainer.workers[0].learner.sac.grads_mut();
                (ga.len(), gc.len())
            };
            let mut acc = vec![0.0f32; na + nc + 4];
            let mut fold = |_: usize, piece: &mut [f32]| {
                for v in piece.iter_mut() {
                    *v += 1.0;
                }
            };
            trainer
                .collective
                .ordered_fold_f32(&mut acc, 1 << 16, &mut fold);
            let repeats = 20;
            let t0 = Instant::now();
            for _ in 0..repeats {
                trainer
                    .collective
                    .ordered_fold_f32(&mut acc, 1 << 16, &mut fold);
            }
            progress.say(&format!(
                "train_gradient_chain_ms_{split} {:.2} ms for {} values",
                1e3 * t0.elapsed().as_secs_f64() / f64::from(repeats),
                acc.len()
            ));
            // Every rank's traffic over the whole epoch (the cycles' other exchanges
            // included), per update.
            let mine = format!("{} {}", traffic.bytes_sent, traffic.secs);
            if let Some(all) = trainer.collective.gather_bytes(mine.into_bytes()) {
                for (rank, b) in all.iter().enumerate() {
                    let text = String::from_utf8_lossy(b);
                    let mut it = text
                        .split(' ')
                        .map(|v| v.parse::<f64>().unwrap_or(f64::NAN));
                    let (bytes, secs) =
                        (it.next().unwrap_or(f64::NAN), it.next().unwrap_or(f64::NAN));
                    progress.say(&format!(
                        "train_sent_bytes_per_update_{split}_rank{rank} {:.0} bytes",
                        bytes / updates
                    ));
                    progress.say(&format!(
                        "train_collective_ms_per_update_{split}_rank{rank} {:.2} ms",
                        1e3 * secs / updates
                    ));
                }
            }
        }
        out.push(t);
    }
    if let Some(first) = out.first().copied().filter(|_| root) {
        for t in &out[1..] {
            progress.say(&format!(
                "# {} workers against {}: episodes/s x{:.2}, batches/s x{:.2}",
                t.workers,
                first.workers,
                t.episodes_per_sec / first.episodes_per_sec,
                t.batches_per_sec / first.batches_per_sec
            ));
        }
    }
    Ok(out)
}

/// `bench rollout`: control steps per second of policy rollouts for each architecture.
pub fn rollout(archs: &[Arch], episodes: u32, progress: &dyn Progress) -> Result<(), Error> {
    for &a in archs {
        let v = rollout_steps_per_sec(a, episodes)?;
        progress.say(&format!(
            "rollout_steps_per_sec_{} {v:.0} control_steps/s",
            a.name()
        ));
    }
    Ok(())
}

/// `bench random-policy`: [`random_policy_success`] per class, and the global rate.
pub fn random_policy(
    kind: GoalKind,
    n_blocks: usize,
    goals_per_class: usize,
    seed: u64,
    progress: &dyn Progress,
) -> Result<f64, Error> {
    let config = world_for(kind, n_blocks)?;
    let rates: Vec<(String, f64, f64)> = random_policy_success(
        &config,
        kind,
        goals_per_class,
        seed,
        EPISODE_STEPS,
        goals::BaseDraw::ClearOfStart,
        0.0,
    )?
    .into_iter()
    .map(|c| (c.class, c.success_rate, c.mean_final_reward))
    .collect();
    progress.say(&format!(
        "# class    success  final reward ({})",
        match kind {
            GoalKind::Continuous => "blocks placed",
            GoalKind::Semantic => "blocks whose entries match",
        }
    ));
    for (class, r, reward) in &rates {
        progress.say(&format!("{class:8} {r:.3}  {reward:.2}"));
    }
    let global = rates.iter().map(|(_, r, _)| r).sum::<f64>() / rates.len().max(1) as f64;
    progress.say(&format!("random_policy_global_sr {global:.3} success_rate"));
    Ok(global)
}

/// World throughput: control steps per second with random actions and a reset every 200 steps,
/// on the calling thread.
pub fn world_steps_per_sec(config: &WorldConfig, steps: u64, seed: u64) -> Result<f64, Error> {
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
pub fn rollout_steps_per_sec(arch: Arch, episodes: u32) -> Result<f64, Error> {
    let config = WorldConfig::default();
    let layout = GoalLayout::new(config.n_blocks)?;
    let sac = AnySac::new(
        arch,
        Dims::semantic(config.n_blocks),
        SacConfig::default(),
        0,
    );
    let mut learner = crate::learn::train::learner::Learner::new(
        sac,
        GoalKind::Semantic,
        layout,
        config.obs_len(),
    );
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
