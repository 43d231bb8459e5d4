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
//! Checksums (format 2): the state document's BLAKE3 hash is the 32-byte `u8` tensor
//! `checksum`, and the document holds the hash of every other tensor (name, type, shape and
//! bytes, in name order) as `tensors_blake3`. [`read`] checks both before anything is taken
//! from the file, so a flipped byte or a cut file is refused ([`CheckpointError::Damaged`],
//! [`CheckpointError::Format`]) instead of resuming from wrong state. Format 1 (before the
//! checksums) is still read, unchecked.
//!
//! A checkpoint is written to `NAME.tmp`, synced and renamed over `NAME`: a run killed while
//! writing (or out of disk space) keeps the previous checkpoint, and a failed write removes
//! its `.tmp`. Under MPI, rank 0 writes the run's one checkpoint (the other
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

/// Version of the layout above: 2 added the checksums. Format 1 is still read.
pub const CHECKPOINT_FORMAT: u32 = 2;
/// The oldest format this build reads.
const OLDEST_FORMAT: u32 = 1;
const META_KEY: &str = "autotelic";
/// The tensor holding the BLAKE3 hash of the state document.
const CHECKSUM_TENSOR: &str = "checksum";

#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: not a checkpoint: {reason}")]
    Format { path: String, reason: String },
    #[error("{path}: checkpoint format {found}, this build reads {OLDEST_FORMAT} to {expected}")]
    Version {
        path: String,
        found: u32,
        expected: u32,
    },
    /// A checksum that does not match: the file changed after it was written.
    #[error(
        "{path}: the checkpoint is damaged: its {what} hash to {calculated}, it was saved with \
         {saved}; refusing to resume from it (restore a copy of the run directory, or start the \
         run again)"
    )]
    Damaged {
        path: String,
        what: &'static str,
        saved: String,
        calculated: String,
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
    /// BLAKE3 of every tensor but `checksum` ([`tensors_blake3`]), hex; empty in format 1.
    #[serde(default)]
    tensors_blake3: String,
}

/// The hash of a checkpoint's tensors other than [`CHECKSUM_TENSOR`], in name order: each
/// one's name, type, shape and bytes, with their lengths, so that no two layouts hash alike.
fn tensors_blake3<'a>(
    tensors: impl IntoIterator<Item = (&'a str, Dtype, &'a [usize], &'a [u8])>,
) -> String {
    let mut sorted: Vec<_> = tensors
        .into_iter()
        .filter(|(name, ..)| *name != CHECKSUM_TENSOR)
        .collect();
    sorted.sort_by(|a, b| a.0.cmp(b.0));
    let mut h = blake3::Hasher::new();
    for (name, dtype, shape, data) in sorted {
        h.update(&(name.len() as u64).to_le_bytes());
        h.update(name.as_bytes());
        h.update(format!("{dtype:?}").as_bytes());
        h.update(&(shape.len() as u64).to_le_bytes());
        for d in shape {
            h.update(&(*d as u64).to_le_bytes());
        }
        h.update(&(data.len() as u64).to_le_bytes());
        h.update(data);
    }
    h.finalize().to_hex().to_string()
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
        tensors_blake3: tensors_blake3(tensors.iter().map(|t| {
            (
                t.name.as_str(),
                t.dtype(),
                t.shape.as_slice(),
                t.data.as_slice(),
            )
        })),
    };
    let document = serde_json::to_string(&meta).expect("state serialises");
    let checksum = *blake3::hash(document.as_bytes()).as_bytes();
    let mut parts: Vec<(&str, Dtype, &[usize], &[u8])> = tensors
        .iter()
        .map(|t| {
            (
                t.name.as_str(),
                t.dtype(),
                t.shape.as_slice(),
                t.data.as_slice(),
            )
        })
        .collect();
    let checksum_shape = [32usize];
    parts.push((CHECKSUM_TENSOR, Dtype::U8, &checksum_shape, &checksum));
    let tmp = path.with_extension("safetensors.tmp");
    if let Err(source) = write_safetensors(&tmp, &parts, (META_KEY, &document)) {
        // A full disk or a failed sync leaves a partial file: the previous checkpoint stays,
        // the space is freed.
        let _ = std::fs::remove_file(&tmp);
        return Err(CheckpointError::Io {
            path: tmp.display().to_string(),
            source,
        });
    }
    std::fs::rename(&tmp, path).map_err(io)?;
    Ok(())
}

/// Writes a safetensors file at `path`, streaming: the header (the tensors in name order, their
/// data in that order, one metadata key), then each tensor's bytes, then a sync. The file is
/// created at `path` itself (the caller's `.tmp`), so a process killed while writing leaves
/// that one file, which the next save truncates (the safetensors crate's own writer goes
/// through a randomly named temporary that a kill would leave behind).
fn write_safetensors(
    path: &Path,
    tensors: &[(&str, Dtype, &[usize], &[u8])],
    metadata: (&str, &str),
) -> std::io::Result<()> {
    use std::io::Write as _;
    let mut sorted: Vec<_> = tensors.to_vec();
    sorted.sort_by(|a, b| a.0.cmp(b.0));
    // A JSON object with sorted keys: "__metadata__" sorts before the (lower-case) names.
    let mut header = serde_json::Map::new();
    header.insert(
        "__metadata__".into(),
        serde_json::json!({ metadata.0: metadata.1 }),
    );
    let mut offset = 0usize;
    for (name, dtype, shape, data) in &sorted {
        let end = offset + data.len();
        header.insert(
            (*name).to_string(),
            serde_json::json!({ "dtype": dtype, "shape": shape, "data_offsets": [offset, end] }),
        );
        offset = end;
    }
    let mut header = serde_json::to_vec(&header).map_err(std::io::Error::other)?;
    // Padded to 8 bytes with spaces, as safetensors pads its headers.
    header.resize(header.len().div_ceil(8) * 8, b' ');
    let file = std::fs::File::create(path)?;
    let mut w = std::io::BufWriter::with_capacity(1 << 20, &file);
    w.write_all(&(header.len() as u64).to_le_bytes())?;
    w.write_all(&header)?;
    for (.., data) in &sorted {
        w.write_all(data)?;
    }
    w.flush()?;
    drop(w);
    file.sync_all()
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

/// The checkpoint file at `path`, its checksums checked ([`verify`]).
fn read(path: &Path) -> Result<Vec<u8>, CheckpointError> {
    let bytes = std::fs::read(path).map_err(|source| CheckpointError::Io {
        path: path.display().to_string(),
        source,
    })?;
    verify(&bytes, path)?;
    Ok(bytes)
}

/// Checks a checkpoint's bytes before anything is taken from them: the safetensors layout
/// (a cut file fails here), the format, and in format 2 the state document's and the
/// tensors' checksums. [`peek_bytes`] and [`load_bytes`] expect bytes that passed.
pub fn verify(bytes: &[u8], path: &Path) -> Result<(), CheckpointError> {
    let st = SafeTensors::deserialize(bytes)
        .map_err(|e| format_err(path, format!("cut short or damaged ({e})")))?;
    let document = document_of(bytes, path)?;
    if format_of(&document, path)? < 2 {
        return Ok(());
    }
    let damaged = |what, saved: String, calculated: String| CheckpointError::Damaged {
        path: path.display().to_string(),
        what,
        saved,
        calculated,
    };
    let saved = st
        .tensor(CHECKSUM_TENSOR)
        .ok()
        .filter(|t| t.dtype() == Dtype::U8 && t.data().len() == 32)
        .map(|t| {
            t.data()
                .iter()
                .map(|b| format!("{b:02x}"))
                .collect::<String>()
        })
        .ok_or_else(|| format_err(path, format!("no 32-byte {CHECKSUM_TENSOR:?} tensor")))?;
    let calculated = blake3::hash(document.as_bytes()).to_hex().to_string();
    if saved != calculated {
        return Err(damaged("state document", saved, calculated));
    }
    let meta: Meta =
        serde_json::from_str(&document).map_err(|e| format_err(path, e.to_string()))?;
    let views: Vec<(&str, TensorView)> = st.iter().collect();
    let calculated = tensors_blake3(
        views
            .iter()
            .map(|(name, t)| (*name, t.dtype(), t.shape(), t.data())),
    );
    if meta.tensors_blake3 != calculated {
        return Err(damaged("tensors", meta.tensors_blake3, calculated));
    }
    Ok(())
}

/// `bytes` (a checkpoint edited on purpose: a test's, a fuzz target's) with its checksums
/// made to match again, so that what lies beneath them can be exercised. `None` when the
/// file's layout or state document does not parse.
#[doc(hidden)]
pub fn reseal(bytes: &[u8]) -> Option<Vec<u8>> {
    let st = SafeTensors::deserialize(bytes).ok()?;
    let (_, metadata) = SafeTensors::read_metadata(bytes).ok()?;
    let document = metadata.metadata().as_ref()?.get(META_KEY)?;
    let mut meta: serde_json::Value = serde_json::from_str(document).ok()?;
    let views: Vec<(&str, TensorView)> = st.iter().collect();
    let digest = tensors_blake3(
        views
            .iter()
            .map(|(name, t)| (*name, t.dtype(), t.shape(), t.data())),
    );
    meta.as_object_mut()?
        .insert("tensors_blake3".into(), serde_json::Value::String(digest));
    let document = meta.to_string();
    let checksum = *blake3::hash(document.as_bytes()).as_bytes();
    let mut views: Vec<(String, TensorView)> = st
        .tensors()
        .into_iter()
        .filter(|(name, _)| name != CHECKSUM_TENSOR)
        .collect();
    views.push((
        CHECKSUM_TENSOR.to_string(),
        TensorView::new(Dtype::U8, vec![32], &checksum).ok()?,
    ));
    safetensors::serialize(
        views,
        Some(HashMap::from([(META_KEY.to_string(), document)])),
    )
    .ok()
}

fn format_err(path: &Path, reason: impl Into<String>) -> CheckpointError {
    CheckpointError::Format {
        path: path.display().to_string(),
        reason: reason.into(),
    }
}

/// The state document (the JSON under [`META_KEY`]) of a checkpoint's bytes.
fn document_of(bytes: &[u8], path: &Path) -> Result<String, CheckpointError> {
    let (_, metadata) =
        SafeTensors::read_metadata(bytes).map_err(|e| format_err(path, e.to_string()))?;
    metadata
        .metadata()
        .as_ref()
        .and_then(|m| m.get(META_KEY))
        .cloned()
        .ok_or_else(|| format_err(path, format!("no {META_KEY:?} metadata")))
}

/// The format a state document says it has, refused unless this build reads it.
fn format_of(document: &str, path: &Path) -> Result<u32, CheckpointError> {
    let version: serde_json::Value =
        serde_json::from_str(document).map_err(|e| format_err(path, e.to_string()))?;
    let found = version.get("format").and_then(|v| v.as_u64()).unwrap_or(0);
    let found = u32::try_from(found).unwrap_or(u32::MAX);
    if !(OLDEST_FORMAT..=CHECKPOINT_FORMAT).contains(&found) {
        return Err(CheckpointError::Version {
            path: path.display().to_string(),
            found,
            expected: CHECKPOINT_FORMAT,
        });
    }
    Ok(found)
}

fn meta_of(bytes: &[u8], path: &Path) -> Result<Meta, CheckpointError> {
    let document = document_of(bytes, path)?;
    format_of(&document, path)?;
    serde_json::from_str(&document).map_err(|e| format_err(path, e.to_string()))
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
        // A count from the file: checked before it sizes anything (a hostile count would
        // overflow the products below).
        if n > trainer.config.buffer_episodes {
            return Err(mismatch(
                &format!("worker {g} episodes"),
                n.to_string(),
                format!("at most the buffer's {}", trainer.config.buffer_episodes),
            ));
        }
        let values = |dims: [usize; 3]| {
            dims.iter()
                .try_fold(1usize, |a, &d| a.checked_mul(d))
                .ok_or_else(|| {
                    mismatch(
                        &format!("worker {g} episodes"),
                        n.to_string(),
                        "fewer".into(),
                    )
                })
        };
        let obs = bytes_f32(tensor(
            &format!("worker{g}/obs"),
            Dtype::F32,
            values([n, s + 1, shape.obs_len])?,
        )?);
        let achieved = bytes_f32(tensor(
            &format!("worker{g}/achieved"),
            Dtype::F32,
            values([n, s + 1, shape.goal_len])?,
        )?);
        let actions = bytes_f32(tensor(
            &format!("worker{g}/actions"),
            Dtype::F32,
            values([n, s, shape.action_len])?,
        )?);
        let goal = bytes_f32(tensor(
            &format!("worker{g}/goal"),
            Dtype::F32,
            values([n, 1, shape.goal_len])?,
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The checkpoint of a tiny flat run after one epoch, saved once per test process.
    fn saved() -> &'static [u8] {
        static BYTES: std::sync::OnceLock<Vec<u8>> = std::sync::OnceLock::new();
        BYTES.get_or_init(|| {
            let mut trainer =
                Trainer::new(crate::learn::train::run::tests::tiny("flat"), 5).expect("a trainer");
            let mut writer =
                crate::trace::TraceWriter::new(std::io::Cursor::new(Vec::new())).expect("a writer");
            writer.write_header(&trainer.header("test")).unwrap();
            trainer.epoch(0, &mut writer, |_| {}).unwrap();
            let path = std::env::temp_dir().join(format!(
                "autotelic-checkpoint-test-{}.safetensors",
                std::process::id()
            ));
            save(&mut trainer, &path).unwrap();
            let bytes = std::fs::read(&path).unwrap();
            let _ = std::fs::remove_file(&path);
            bytes
        })
    }

    #[test]
    fn a_saved_checkpoint_verifies_and_a_flipped_byte_anywhere_is_refused() {
        let good = saved();
        let path = Path::new("c.safetensors");
        verify(good, path).expect("the saved checkpoint verifies");
        let header = 8 + u64::from_le_bytes(good[..8].try_into().unwrap()) as usize;
        // Every byte of the length and the header, and 400 spread over the tensors' bytes.
        let data = good.len() - header;
        let positions = (0..header).chain((0..400).map(|i| header + i * data / 400));
        let mut refused = 0;
        for at in positions {
            let mut b = good.to_vec();
            b[at] ^= 0x20;
            match verify(&b, path) {
                Err(CheckpointError::Damaged { .. } | CheckpointError::Format { .. }) => {}
                // A flipped digit of the format number is a format this build does not read.
                Err(CheckpointError::Version { .. }) => {}
                other => panic!("byte {at} flipped: {other:?}"),
            }
            refused += 1;
        }
        assert_eq!(refused, header + 400);
    }

    #[test]
    fn a_cut_checkpoint_is_refused_as_cut_short() {
        let good = saved();
        for len in [
            0,
            4,
            8,
            100,
            good.len() / 3,
            good.len() - 33,
            good.len() - 1,
        ] {
            let e = verify(&good[..len], Path::new("c.safetensors")).unwrap_err();
            assert!(
                e.to_string().contains("cut short or damaged"),
                "cut to {len}: {e}"
            );
        }
    }

    #[test]
    fn a_format_1_checkpoint_without_checksums_is_still_read() {
        let good = saved();
        let st = SafeTensors::deserialize(good).unwrap();
        let (_, metadata) = SafeTensors::read_metadata(good).unwrap();
        let mut meta: serde_json::Value =
            serde_json::from_str(&metadata.metadata().as_ref().unwrap()[META_KEY]).unwrap();
        let object = meta.as_object_mut().unwrap();
        object.insert("format".into(), 1.into());
        object.remove("tensors_blake3");
        let views: Vec<(String, TensorView)> = st
            .tensors()
            .into_iter()
            .filter(|(name, _)| name != CHECKSUM_TENSOR)
            .collect();
        let old = safetensors::serialize(
            views,
            Some(HashMap::from([(META_KEY.to_string(), meta.to_string())])),
        )
        .unwrap();
        let path = Path::new("old.safetensors");
        verify(&old, path).expect("format 1 reads, unchecked");
        let (_, seed, done) = peek_bytes(&old, path).unwrap();
        assert_eq!((seed, done), (5, 1));
        // Format 1 with a flipped tensor byte is read: it has nothing to check it against.
        let mut flipped = old.clone();
        let at = flipped.len() - 3;
        flipped[at] ^= 1;
        assert!(verify(&flipped, path).is_ok());
        // A format this build does not know is refused by number.
        object_format(&old, 9, path);
    }

    fn object_format(bytes: &[u8], format: u64, path: &Path) {
        let st = SafeTensors::deserialize(bytes).unwrap();
        let (_, metadata) = SafeTensors::read_metadata(bytes).unwrap();
        let mut meta: serde_json::Value =
            serde_json::from_str(&metadata.metadata().as_ref().unwrap()[META_KEY]).unwrap();
        meta.as_object_mut()
            .unwrap()
            .insert("format".into(), format.into());
        let other = safetensors::serialize(
            st.tensors(),
            Some(HashMap::from([(META_KEY.to_string(), meta.to_string())])),
        )
        .unwrap();
        match verify(&other, path) {
            Err(CheckpointError::Version { found, .. }) => assert_eq!(found as u64, format),
            other => panic!("{other:?}"),
        }
    }

    /// A worker's episode count is read from the file and sizes the buffer's tensors by
    /// multiplication: a hostile count (with valid checksums) could wrap the product in release
    /// and, were the wrapped value a tensor's length, slice past its end. Counts above the
    /// buffer's capacity are refused first, by name.
    #[test]
    fn a_hostile_episode_count_is_refused_not_multiplied() {
        let good = saved();
        let (_, metadata) = SafeTensors::read_metadata(good).unwrap();
        let mut meta: serde_json::Value =
            serde_json::from_str(&metadata.metadata().as_ref().unwrap()[META_KEY]).unwrap();
        let st = SafeTensors::deserialize(good).unwrap();
        let path = Path::new("hostile.safetensors");
        for episodes in [u64::MAX, 1 << 62, 1 << 40, 1_000_001] {
            meta["workers"][0]["episodes"] = episodes.into();
            let edited = safetensors::serialize(
                st.tensors(),
                Some(HashMap::from([(META_KEY.to_string(), meta.to_string())])),
            )
            .unwrap();
            let sealed = reseal(&edited).expect("reseals");
            verify(&sealed, path).expect("valid checksums");
            let mut trainer =
                Trainer::new(crate::learn::train::run::tests::tiny("flat"), 5).unwrap();
            match load_bytes(&mut trainer, &sealed, path) {
                Err(CheckpointError::Mismatch { what, .. }) => {
                    assert_eq!(what, "worker 0 episodes")
                }
                other => panic!("{episodes} episodes: {:?}", other.map(|_| ())),
            }
        }
    }

    #[test]
    fn reseal_makes_an_edited_checkpoint_verify_again() {
        let good = saved();
        let path = Path::new("c.safetensors");
        let mut b = good.to_vec();
        let at = b.len() - 100;
        b[at] ^= 1;
        assert!(matches!(
            verify(&b, path),
            Err(CheckpointError::Damaged {
                what: "tensors",
                ..
            })
        ));
        let sealed = reseal(&b).expect("reseals");
        verify(&sealed, path).expect("a resealed checkpoint verifies");
    }
}
