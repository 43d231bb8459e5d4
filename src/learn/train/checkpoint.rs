//! Checkpoints: everything a [`Trainer`] needs to continue as if never stopped, in one
//! safetensors file.
//!
//! Tensors (little-endian f32 unless noted): `actor`, `critic`, `target`; the Adam moments
//! `adam/{actor,critic,alpha}/{m,v}`; per worker `w`, its replay buffer as
//! `worker{w}/{obs,achieved,actions,goal}` (episodes x ...) and `worker{w}/class` (u32). The
//! rest (config, seeds, random generator states, normalisers, discovered goals, curriculum,
//! counters) is one JSON document under the metadata key `autotelic` (one key, so the file's
//! bytes do not depend on map order).
//!
//! A checkpoint is written to `NAME.tmp` and renamed over `NAME`: a run killed while writing
//! keeps the previous checkpoint.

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
    #[error("{path}: {what}: the checkpoint has {saved}, this run needs {expected}")]
    Mismatch {
        path: String,
        what: String,
        saved: String,
        expected: String,
    },
}

#[derive(Serialize, Deserialize)]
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
    workers: Vec<WorkerMeta>,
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

/// Writes `trainer`'s whole state to `path` (atomically: `path.tmp`, then a rename).
pub fn save(trainer: &Trainer, path: &Path) -> Result<(), CheckpointError> {
    let shown = path.display().to_string();
    let io = |source| CheckpointError::Io {
        path: shown.clone(),
        source,
    };
    let sac = trainer.sac();
    let (actor, critic, target) = sac.params();
    let opt = sac.optimizer_state();
    let (log_alpha, updates) = sac.scalars();
    let mut tensors: Vec<(String, Dtype, Vec<usize>, Vec<u8>)> = vec![
        (
            "actor".into(),
            Dtype::F32,
            vec![actor.len()],
            f32_bytes(actor),
        ),
        (
            "critic".into(),
            Dtype::F32,
            vec![critic.len()],
            f32_bytes(critic),
        ),
        (
            "target".into(),
            Dtype::F32,
            vec![target.len()],
            f32_bytes(target),
        ),
    ];
    for (name, (_, m, v)) in ["actor", "critic", "alpha"].iter().zip(opt) {
        tensors.push((
            format!("adam/{name}/m"),
            Dtype::F32,
            vec![m.len()],
            f32_bytes(m),
        ));
        tensors.push((
            format!("adam/{name}/v"),
            Dtype::F32,
            vec![v.len()],
            f32_bytes(v),
        ));
    }
    let mut workers = Vec::new();
    for (w, worker) in trainer.workers.iter().enumerate() {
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
        tensors.push((
            format!("worker{w}/obs"),
            Dtype::F32,
            vec![n, s + 1, shape.obs_len],
            f32_bytes(&obs),
        ));
        tensors.push((
            format!("worker{w}/achieved"),
            Dtype::F32,
            vec![n, s + 1, shape.goal_len],
            f32_bytes(&achieved),
        ));
        tensors.push((
            format!("worker{w}/actions"),
            Dtype::F32,
            vec![n, s, shape.action_len],
            f32_bytes(&actions),
        ));
        tensors.push((
            format!("worker{w}/goal"),
            Dtype::F32,
            vec![n, shape.goal_len],
            f32_bytes(&goal),
        ));
        tensors.push((format!("worker{w}/class"), Dtype::U32, vec![n], class));
        workers.push(WorkerMeta {
            goal_rng: worker.goal_rng.clone(),
            noise_rng: worker.noise_rng.clone(),
            batch_rng: worker.batch_rng.clone(),
            buffer_rng: worker.buffer_rng.clone(),
            buffer_stored_total: buffer.stored_total(),
            episodes: n,
        });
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
    };
    let views: Vec<(String, TensorView)> = tensors
        .iter()
        .map(|(name, dtype, shape, data)| {
            let view = TensorView::new(*dtype, shape.clone(), data).expect("sizes match");
            (name.clone(), view)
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
    let bytes = read(path)?;
    let meta = meta_of(&bytes, path)?;
    let config = config_of(&meta, path)?;
    Ok((config, meta.seed, meta.epochs_done))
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
    let bytes = read(path)?;
    let meta = meta_of(&bytes, path)?;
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
    if meta.workers.len() != trainer.workers.len() {
        return Err(mismatch(
            "workers",
            meta.workers.len().to_string(),
            trainer.workers.len().to_string(),
        ));
    }
    let st = SafeTensors::deserialize(&bytes).map_err(|e| format_err(path, e.to_string()))?;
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
    for (w, wm) in meta.workers.iter().enumerate() {
        let shape = trainer.workers[w].buffer.shape();
        let n = wm.episodes;
        let s = shape.steps;
        let obs = bytes_f32(tensor(
            &format!("worker{w}/obs"),
            Dtype::F32,
            n * (s + 1) * shape.obs_len,
        )?);
        let achieved = bytes_f32(tensor(
            &format!("worker{w}/achieved"),
            Dtype::F32,
            n * (s + 1) * shape.goal_len,
        )?);
        let actions = bytes_f32(tensor(
            &format!("worker{w}/actions"),
            Dtype::F32,
            n * s * shape.action_len,
        )?);
        let goal = bytes_f32(tensor(
            &format!("worker{w}/goal"),
            Dtype::F32,
            n * shape.goal_len,
        )?);
        let class = tensor(&format!("worker{w}/class"), Dtype::U32, n)?;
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
            .map_err(|e| format_err(path, format!("worker {w} buffer: {e}")))?;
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
