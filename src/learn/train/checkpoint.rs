//! Checkpoints: everything a [`Trainer`] needs to continue as if never stopped, in one
//! safetensors file.
//!
//! Tensors (little-endian f32 unless noted): `actor`, `critic`, `target`; the Adam moments
//! `adam/{actor,critic,alpha}/{m,v}`; per worker `w` of the run (every process's, numbered in
//! run order), its replay buffer as `worker{w}/{obs,achieved,actions,goal}` (episodes x ...)
//! and `worker{w}/class` (u32). The
//! rest (config, seeds, random generator states, normalisers, discovered goals, curriculum,
//! counters) is one JSON document under the metadata key `autotelic` (one key, so the file's
//! bytes do not depend on map order).
//!
//! A checkpoint is written to `NAME.tmp` and renamed over `NAME`: a run killed while writing
//! keeps the previous checkpoint. Under MPI, rank 0 writes the run's one checkpoint (the other
//! ranks send it their workers) and reads it for all of them on resume; it records the
//! process count, and a resume with another count is refused.

use std::collections::HashMap;
use std::path::Path;

use safetensors::tensor::TensorView;
use safetensors::{Dtype, SafeTensors};
use serde::{Deserialize, Serialize};

use crate::learn::train::buffer::{ReplayBuffer, StoredEpisode};
use crate::learn::train::config::TrainConfig;
use crate::learn::train::curriculum::Curriculum;
use crate::learn::train::discovery::DiscoveredGoals;
use crate::learn::train::normalizer::Normalizer;
use crate::learn::train::run::Trainer;
use crate::sim::rng::Rng;

/// Version of the layout above.
pub const CHECKPOINT_FORMAT: u32 = 1;
const META_KEY: &str = "autotelic";

#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: not a checkpoint: {reason}")]
    Format { path: String, reason: String },
    #[error("{path}: checkpoint format {found}, this build reads {expected}")]
    Version {
        path: String,
        found: u32,
        expected: u32,
    },
    #[error(
        "{path}: written by a run of {saved} process{es}, and this run has {running}: resume \
         it with the same count ({how})",
        es = if *saved == 1 { "" } else { "es" },
        how = if *saved == 1 {
            format!("without mpirun, or `mpirun -n 1 autotelic train --resume {dir}`")
        } else {
            format!("`mpirun -n {saved} autotelic train --resume {dir}`")
        }
    )]
    Processes {
        path: String,
        dir: String,
        saved: usize,
        running: usize,
    },
    #[error("{path}: rank 0 could not read the checkpoint")]
    NotShared { path: String },
    #[error("{path}: {what}: the checkpoint has {saved}, this run needs {expected}")]
    Mismatch {
        path: String,
        what: String,
        saved: String,
        expected: String,
    },
}

#[derive(Clone, Serialize, Deserialize)]
struct WorkerMeta {
    goal_rng: Rng,
    noise_rng: Rng,
    batch_rng: Rng,
    buffer_rng: Rng,
    buffer_stored_total: u64,
    episodes: usize,
}

#[derive(Serialize, Deserialize)]
struct Meta {
    format: u32,
    config_toml: String,
    seed: u64,
    epochs_done: u32,
    episodes_started: u64,
    held_out_dropped: u64,
    cycle_rng: Rng,
    obs_norm: Normalizer,
    goal_norm: Option<Normalizer>,
    discovered: DiscoveredGoals,
    curriculum: Curriculum,
    log_alpha: f32,
    updates: u64,
    adam_steps: [u64; 3],
    /// The run's workers, every process's, in run order.
    workers: Vec<WorkerMeta>,
    /// Processes (MPI ranks) that wrote it; checkpoints from before the field are 1.
    #[serde(default = "one_process")]
    processes: usize,
}

fn one_process() -> usize {
    1
}

fn f32_bytes(v: &[f32]) -> Vec<u8> {
    let mut out = Vec::with_capacity(4 * v.len());
    for x in v {
        out.extend_from_slice(&x.to_le_bytes());
    }
    out
}

fn bytes_f32(b: &[u8]) -> Vec<f32> {
    b.chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

/// One tensor of a checkpoint: name, type, shape, little-endian bytes.
#[derive(Serialize, Deserialize)]
struct Tensor {
    name: String,
    /// `Dtype::U32` when set, else `Dtype::F32` (the only two a checkpoint holds).
    u32: bool,
    shape: Vec<usize>,
    data: Vec<u8>,
}

impl Tensor {
    fn f32(name: String, shape: Vec<usize>, values: &[f32]) -> Tensor {
        Tensor {
            name,
            u32: false,
            shape,
            data: f32_bytes(values),
        }
    }
    fn dtype(&self) -> Dtype {
        if self.u32 {
            Dtype::U32
        } else {
            Dtype::F32
        }
    }
}

/// What a process holds of its workers: their buffers as tensors (named by their index in
/// the run) and their random streams. Sent to rank 0, which writes the one checkpoint.
#[derive(Serialize, Deserialize)]
struct WorkerParts {
    tensors: Vec<Tensor>,
    metas: Vec<WorkerMeta>,
}

fn worker_parts(trainer: &Trainer) -> WorkerParts {
    let mut tensors = Vec::new();
    let mut metas = Vec::new();
    for (w, worker) in trainer.workers.iter().enumerate() {
        let g = trainer.first_worker() + w;
        let buffer = &worker.buffer;
        let shape = buffer.shape();
        let n = buffer.len();
        let mut obs = Vec::with_capacity(n * (shape.steps + 1) * shape.obs_len);
        let mut achieved = Vec::new();
        let mut actions = Vec::new();
        let mut goal = Vec::new();
        let mut class = Vec::new();
        for i in 0..n {
            let e = buffer.episode(i);
            obs.extend_from_slice(&e.obs);
            achieved.extend_from_slice(&e.achieved);
            actions.extend_from_slice(&e.actions);
            goal.extend_from_slice(&e.goal);
            class.extend_from_slice(&(e.class as u32).to_le_bytes());
        }
        let s = shape.steps;
        tensors.push(Tensor::f32(
            format!("worker{g}/obs"),
            vec![n, s + 1, shape.obs_len],
            &obs,
        ));
        tensors.push(Tensor::f32(
            format!("worker{g}/achieved"),
            vec![n, s + 1, shape.goal_len],
            &achieved,
        ));
        tensors.push(Tensor::f32(
            format!("worker{g}/actions"),
            vec![n, s, shape.action_len],
            &actions,
        ));
        tensors.push(Tensor::f32(
            format!("worker{g}/goal"),
            vec![n, shape.goal_len],
            &goal,
        ));
        tensors.push(Tensor {
            name: format!("worker{g}/class"),
            u32: true,
            shape: vec![n],
            data: class,
        });
        metas.push(WorkerMeta {
            goal_rng: worker.goal_rng.clone(),
            noise_rng: worker.noise_rng.clone(),
            batch_rng: worker.batch_rng.clone(),
            buffer_rng: worker.buffer_rng.clone(),
            buffer_stored_total: buffer.stored_total(),
            episodes: n,
        });
    }
    WorkerParts { tensors, metas }
}

/// Writes `trainer`'s whole state to `path` (atomically: `path.tmp`, then a rename). Every
/// process calls it: the others send their workers' parts to rank 0, which writes the file.
pub fn save(trainer: &mut Trainer, path: &Path) -> Result<(), CheckpointError> {
    let shown = path.display().to_string();
    let io = |source| CheckpointError::Io {
        path: shown.clone(),
        source,
    };
    let local = worker_parts(trainer);
    let parts: Vec<WorkerParts> = if trainer.collective.size() == 1 {
        vec![local]
    } else {
        let bytes = bincode::serialize(&local).expect("parts serialise");
        let Some(all) = trainer.collective.gather_bytes(bytes) else {
            return Ok(());
        };
        // Decoded rank by rank, each message dropped once decoded: rank 0 holds the run's
        // buffers once, not twice.
        all.into_iter()
            .enumerate()
            .map(|(rank, b)| {
                bincode::deserialize(&b).map_err(|e| {
                    format_err(
                        path,
                        format!("the workers of rank {rank} do not decode: {e}"),
                    )
                })
            })
            .collect::<Result<_, _>>()?
    };
    let sac = trainer.sac();
    let (actor, critic, target) = sac.params();
    let opt = sac.optimizer_state();
    let (log_alpha, updates) = sac.scalars();
    let mut tensors: Vec<Tensor> = vec![
        Tensor::f32("actor".into(), vec![actor.len()], actor),
        Tensor::f32("critic".into(), vec![critic.len()], critic),
        Tensor::f32("target".into(), vec![target.len()], target),
    ];
    for (name, (_, m, v)) in ["actor", "critic", "alpha"].iter().zip(opt) {
        tensors.push(Tensor::f32(format!("adam/{name}/m"), vec![m.len()], m));
        tensors.push(Tensor::f32(format!("adam/{name}/v"), vec![v.len()], v));
    }
    let mut workers = Vec::new();
    for p in parts {
        tensors.extend(p.tensors);
        workers.extend(p.metas);
    }
    let meta = Meta {
        format: CHECKPOINT_FORMAT,
        config_toml: trainer.config.to_toml(),
        seed: trainer.seed,
        epochs_done: trainer.epochs_done,
        episodes_started: trainer.episodes_started,
        held_out_dropped: trainer.held_out_dropped,
        cycle_rng: trainer.cycle_rng.clone(),
        obs_norm: trainer.obs_norm.clone(),
        goal_norm: trainer.goal_norm.clone(),
        discovered: trainer.discovered.clone(),
        curriculum: trainer.curriculum.clone(),
        log_alpha,
        updates,
        adam_steps: opt.map(|(t, _, _)| t),
        workers,
        processes: trainer.collective.size(),
    };
    let views: Vec<(String, TensorView)> = tensors
        .iter()
        .map(|t| {
            let view = TensorView::new(t.dtype(), t.shape.clone(), &t.data).expect("sizes match");
            (t.name.clone(), view)
        })
        .collect();
    let info = HashMap::from([(
        META_KEY.to_string(),
        serde_json::to_string(&meta).expect("state serialises"),
    )]);
    let tmp = path.with_extension("safetensors.tmp");
    safetensors::serialize_to_file(views, Some(info), &tmp).map_err(|e| CheckpointError::Io {
        path: tmp.display().to_string(),
        source: std::io::Error::other(e.to_string()),
    })?;
    std::fs::File::open(&tmp)
        .and_then(|f| f.sync_all())
        .map_err(io)?;
    std::fs::rename(&tmp, path).map_err(io)?;
    Ok(())
}

/// The config and seed a checkpoint was written with (to build the [`Trainer`] to load into).
pub fn peek(path: &Path) -> Result<(TrainConfig, u64, u32), CheckpointError> {
    peek_bytes(&read(path)?, path)
}

/// [`peek`] of a checkpoint's bytes.
pub fn peek_bytes(bytes: &[u8], path: &Path) -> Result<(TrainConfig, u64, u32), CheckpointError> {
    let meta = meta_of(bytes, path)?;
    let config = config_of(&meta, path)?;
    Ok((config, meta.seed, meta.epochs_done))
}

/// The checkpoint at `path` as this process needs it: rank 0 reads the file and sends every
/// other rank a checkpoint of its own (the state document, the networks, and that rank's
/// workers' buffers only), so that no rank holds the others' buffers and the ranks need not
/// share the run directory.
pub fn read_shared(
    collective: &mut dyn crate::learn::train::collective::Collective,
    path: &Path,
) -> Result<Vec<u8>, CheckpointError> {
    if collective.size() == 1 {
        return read(path);
    }
    let size = collective.size();
    if collective.rank() != 0 {
        // An empty message: rank 0 could not read it (and says why itself).
        let mine = collective.scatter_bytes(None);
        if mine.is_empty() {
            return Err(CheckpointError::NotShared {
                path: path.display().to_string(),
            });
        }
        return Ok(mine);
    }
    let whole = read(path).and_then(|b| meta_of(&b, path).map(|m| (b, m)));
    let (bytes, meta) = match whole {
        Ok(x) => x,
        Err(e) => {
            collective.scatter_bytes(Some(&mut |_| Vec::new()));
            return Err(e);
        }
    };
    // A checkpoint of another process count gives each rank a share that `load_bytes`
    // refuses with the count to use (the state document is whole in every share).
    let per_rank = meta.workers.len() / size;
    let mut part = |r: usize| -> Vec<u8> {
        if r == 0 {
            return Vec::new();
        }
        rank_part(&bytes, r * per_rank..(r + 1) * per_rank).unwrap_or_default()
    };
    collective.scatter_bytes(Some(&mut part));
    Ok(bytes)
}

/// The checkpoint `bytes` with only the workers in `workers` (run indices) among the
/// per-worker tensors.
fn rank_part(bytes: &[u8], workers: std::ops::Range<usize>) -> Option<Vec<u8>> {
    let st = SafeTensors::deserialize(bytes).ok()?;
    let (_, metadata) = SafeTensors::read_metadata(bytes).ok()?;
    let keep = |name: &str| match name.strip_prefix("worker") {
        Some(rest) => rest
            .split('/')
            .next()
            .and_then(|w| w.parse::<usize>().ok())
            .is_some_and(|w| workers.contains(&w)),
        None => true,
    };
    let views: Vec<(String, TensorView)> = st
        .tensors()
        .into_iter()
        .filter(|(name, _)| keep(name))
        .collect();
    safetensors::serialize(views, metadata.metadata().clone()).ok()
}

fn read(path: &Path) -> Result<Vec<u8>, CheckpointError> {
    std::fs::read(path).map_err(|source| CheckpointError::Io {
        path: path.display().to_string(),
        source,
    })
}

fn format_err(path: &Path, reason: impl Into<String>) -> CheckpointError {
    CheckpointError::Format {
        path: path.display().to_string(),
        reason: reason.into(),
    }
}

fn meta_of(bytes: &[u8], path: &Path) -> Result<Meta, CheckpointError> {
    let (_, metadata) =
        SafeTensors::read_metadata(bytes).map_err(|e| format_err(path, e.to_string()))?;
    let json = metadata
        .metadata()
        .as_ref()
        .and_then(|m| m.get(META_KEY))
        .ok_or_else(|| format_err(path, format!("no {META_KEY:?} metadata")))?;
    let version: serde_json::Value =
        serde_json::from_str(json).map_err(|e| format_err(path, e.to_string()))?;
    let found = version.get("format").and_then(|v| v.as_u64()).unwrap_or(0) as u32;
    if found != CHECKPOINT_FORMAT {
        return Err(CheckpointError::Version {
            path: path.display().to_string(),
            found,
            expected: CHECKPOINT_FORMAT,
        });
    }
    serde_json::from_str(json).map_err(|e| format_err(path, e.to_string()))
}

fn config_of(meta: &Meta, path: &Path) -> Result<TrainConfig, CheckpointError> {
    TrainConfig::from_recorded_toml(&meta.config_toml, &path.display().to_string())
        .map_err(|e| format_err(path, e.to_string()))
}

/// Loads a checkpoint into `trainer`, which must have been built from the checkpoint's config
/// and seed ([`peek`]); afterwards it continues exactly where the saved run stood.
pub fn load(trainer: &mut Trainer, path: &Path) -> Result<(), CheckpointError> {
    load_bytes(trainer, &read(path)?, path)
}

/// [`load`] of a checkpoint's bytes (every process loads its own workers from them).
pub fn load_bytes(trainer: &mut Trainer, bytes: &[u8], path: &Path) -> Result<(), CheckpointError> {
    let meta = meta_of(bytes, path)?;
    let mismatch = |what: &str, saved: String, expected: String| CheckpointError::Mismatch {
        path: path.display().to_string(),
        what: what.into(),
        saved,
        expected,
    };
    if config_of(&meta, path)? != trainer.config {
        return Err(mismatch(
            "config",
            meta.config_toml.clone(),
            trainer.config.to_toml(),
        ));
    }
    if meta.seed != trainer.seed {
        return Err(mismatch(
            "seed",
            meta.seed.to_string(),
            trainer.seed.to_string(),
        ));
    }
    if meta.processes != trainer.collective.size() {
        return Err(CheckpointError::Processes {
            path: path.display().to_string(),
            dir: path
                .parent()
                .map_or_else(|| ".".into(), |d| d.display().to_string()),
            saved: meta.processes,
            running: trainer.collective.size(),
        });
    }
    if meta.workers.len() != trainer.total_workers() {
        return Err(mismatch(
            "workers",
            meta.workers.len().to_string(),
            trainer.total_workers().to_string(),
        ));
    }
    let st = SafeTensors::deserialize(bytes).map_err(|e| format_err(path, e.to_string()))?;
    let tensor = |name: &str, dtype: Dtype, len: usize| -> Result<&[u8], CheckpointError> {
        let t = st
            .tensor(name)
            .map_err(|e| format_err(path, format!("tensor {name}: {e}")))?;
        let n: usize = t.shape().iter().product();
        if t.dtype() != dtype || n != len {
            return Err(mismatch(
                &format!("tensor {name}"),
                format!("{:?} {:?}", t.dtype(), t.shape()),
                format!("{dtype:?} with {len} values"),
            ));
        }
        Ok(t.data())
    };
    {
        let sac = &mut trainer.workers[0].learner.sac;
        let (a, c, t) = sac.params_mut();
        for (buf, name) in [(a, "actor"), (c, "critic"), (t, "target")] {
            let data = bytes_f32(tensor(name, Dtype::F32, buf.len())?);
            buf.copy_from_slice(&data);
        }
        let lens: Vec<usize> = sac
            .optimizer_state()
            .iter()
            .map(|(_, m, _)| m.len())
            .collect();
        let mut moments = Vec::new();
        for (name, &len) in ["actor", "critic", "alpha"].iter().zip(&lens) {
            let m = bytes_f32(tensor(&format!("adam/{name}/m"), Dtype::F32, len)?);
            let v = bytes_f32(tensor(&format!("adam/{name}/v"), Dtype::F32, len)?);
            moments.push((m, v));
        }
        sac.set_optimizer_state([0, 1, 2].map(|i| {
            (
                meta.adam_steps[i],
                moments[i].0.as_slice(),
                moments[i].1.as_slice(),
            )
        }));
        sac.set_scalars(meta.log_alpha, meta.updates);
    }
    let first = trainer.first_worker();
    let local = trainer.workers.len();
    for (w, wm) in meta.workers[first..first + local].iter().enumerate() {
        let g = first + w;
        let shape = trainer.workers[w].buffer.shape();
        let n = wm.episodes;
        let s = shape.steps;
        let obs = bytes_f32(tensor(
            &format!("worker{g}/obs"),
            Dtype::F32,
            n * (s + 1) * shape.obs_len,
        )?);
        let achieved = bytes_f32(tensor(
            &format!("worker{g}/achieved"),
            Dtype::F32,
            n * (s + 1) * shape.goal_len,
        )?);
        let actions = bytes_f32(tensor(
            &format!("worker{g}/actions"),
            Dtype::F32,
            n * s * shape.action_len,
        )?);
        let goal = bytes_f32(tensor(
            &format!("worker{g}/goal"),
            Dtype::F32,
            n * shape.goal_len,
        )?);
        let class = tensor(&format!("worker{g}/class"), Dtype::U32, n)?;
        let (ol, gl, al) = (
            (s + 1) * shape.obs_len,
            (s + 1) * shape.goal_len,
            s * shape.action_len,
        );
        let episodes = (0..n)
            .map(|i| StoredEpisode {
                obs: obs[i * ol..(i + 1) * ol].to_vec(),
                achieved: achieved[i * gl..(i + 1) * gl].to_vec(),
                actions: actions[i * al..(i + 1) * al].to_vec(),
                goal: goal[i * shape.goal_len..(i + 1) * shape.goal_len].to_vec(),
                steps: s,
                class: u32::from_le_bytes(class[4 * i..4 * i + 4].try_into().expect("4 bytes"))
                    as usize,
            })
            .collect();
        let capacity = trainer.config.buffer_episodes;
        let worker = &mut trainer.workers[w];
        worker.buffer = ReplayBuffer::from_parts(shape, capacity, episodes, wm.buffer_stored_total)
            .map_err(|e| format_err(path, format!("worker {g} buffer: {e}")))?;
        worker.goal_rng = wm.goal_rng.clone();
        worker.noise_rng = wm.noise_rng.clone();
        worker.batch_rng = wm.batch_rng.clone();
        worker.buffer_rng = wm.buffer_rng.clone();
    }
    trainer.epochs_done = meta.epochs_done;
    trainer.episodes_started = meta.episodes_started;
    trainer.held_out_dropped = meta.held_out_dropped;
    trainer.cycle_rng = meta.cycle_rng;
    trainer.obs_norm = meta.obs_norm;
    trainer.goal_norm = meta.goal_norm;
    trainer.discovered = meta.discovered;
    trainer.curriculum = meta.curriculum;
    trainer.sync_workers();
    Ok(())
}
