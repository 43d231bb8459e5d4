//! Writing traces: [`TraceWriter`].

use std::{
    collections::{BTreeMap, HashSet},
    fs::File,
    io::{BufWriter, Seek, Write},
    path::{Path, PathBuf},
};

use super::{
    pb::{EpisodeEnd, EpisodeStart, EpochMetrics, RunHeader, Step},
    schema::{Topic, DESCRIPTOR_SET, FORMAT_VERSION, LIBRARY, MESSAGE_ENCODING, SCHEMA_ENCODING},
    TraceError,
};

/// Target uncompressed size of a chunk. A chunk is closed at the end of every episode anyway;
/// this only splits very long episodes.
const CHUNK_SIZE: u64 = 1 << 20;

/// How a [`TraceWriter`] writes.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TraceWriterOptions {
    /// zstd level of the chunks, `None` for uncompressed chunks. Default: `Some(3)`.
    pub zstd_level: Option<u32>,
    /// Logical time, in nanoseconds, that each step advances the messages' `log_time`. It only
    /// spreads the messages on a timeline in viewers; the wall clock is never used. Default:
    /// 40 ms.
    pub step_period_ns: u64,
    /// Whether [`TraceWriter::end_episode`] also asks the OS to write the file to the disk
    /// (`fsync`), so a power loss, not only a killed process, keeps every finished episode.
    /// Only traces opened with [`TraceWriter::create`] can be synced. Default: `true`.
    pub sync_each_episode: bool,
}

impl Default for TraceWriterOptions {
    fn default() -> Self {
        TraceWriterOptions {
            zstd_level: Some(3),
            step_period_ns: 40_000_000,
            sync_each_episode: true,
        }
    }
}

/// Writes a trace: an MCAP file with the five autotelic channels.
///
/// Call [`write_header`](Self::write_header) first, then any sequence of episodes
/// ([`start_episode`](Self::start_episode), [`step`](Self::step)s,
/// [`end_episode`](Self::end_episode)) and [`write_metrics`](Self::write_metrics), then
/// [`finish`](Self::finish). Episodes may interleave; each one's steps come in order.
///
/// The output is a pure function of the records written: message times come from a logical
/// clock, the MCAP header's library string is fixed, and zstd runs single-threaded, so two runs
/// with the same seed produce byte-identical files.
///
/// Every [`end_episode`](Self::end_episode) (and [`write_metrics`](Self::write_metrics)) closes
/// the current chunk and flushes the output, so a process killed later loses at most the
/// episodes in flight; the file up to there is read
/// back by [`read_trace`](super::read_trace) with a [`DataLoss`](super::DataLoss). A writer
/// dropped without [`finish`](Self::finish) still writes the summary, ignoring errors.
pub struct TraceWriter<W: Write + Seek> {
    mcap: mcap::Writer<W>,
    /// Channel id of each topic, indexed by [`Topic::index`].
    channels: [u16; Topic::ALL.len()],
    options: TraceWriterOptions,
    /// A second handle on the output file, for `fsync`; `None` for other outputs.
    sync: Option<File>,
    /// The output file's path, which write errors name; `None` for other outputs.
    path: Option<PathBuf>,
    /// `log_time` of the next message, in nanoseconds.
    clock_ns: u64,
    /// MCAP sequence number of the next message.
    sequence: u32,
    header_written: bool,
    /// Episodes started and not ended, with the number of steps written so far.
    open: BTreeMap<u64, u32>,
    /// Every episode id started so far, to reject duplicates.
    started: HashSet<u64>,
}

impl TraceWriter<BufWriter<File>> {
    /// Creates (or truncates) the file at `path` and starts a trace in it, with the default
    /// options.
    pub fn create(path: impl AsRef<Path>) -> Result<Self, TraceError> {
        Self::create_with_options(path, TraceWriterOptions::default())
    }

    /// Creates (or truncates) the file at `path` and starts a trace in it.
    ///
    /// The writer holds an exclusive advisory lock (`flock`) on the file until it is dropped,
    /// so that a reader can tell a trace being written from one cut short
    /// ([`is_being_written`]); a file locked by another writer is refused
    /// ([`TraceError::Locked`]) before it is truncated.
    pub fn create_with_options(
        path: impl AsRef<Path>,
        options: TraceWriterOptions,
    ) -> Result<Self, TraceError> {
        let path = path.as_ref();
        let io_err = |source| TraceError::Io {
            path: path.to_path_buf(),
            source,
        };
        let file = std::fs::OpenOptions::new()
            .write(true)
            .create(true)
            .truncate(false)
            .open(path)
            .map_err(io_err)?;
        lock_exclusive(&file, path)?;
        file.set_len(0).map_err(io_err)?;
        let sync = if options.sync_each_episode {
            Some(file.try_clone().map_err(io_err)?)
        } else {
            None
        };
        let mut writer = Self::with_options(BufWriter::new(file), options)?;
        writer.sync = sync;
        writer.path = Some(path.to_path_buf());
        Ok(writer)
    }
}

/// Takes the exclusive lock of the trace `file` (at `path`, for the error), as a writer holds
/// it: refused with [`TraceError::Locked`] while another writer holds it. A reader's probe
/// ([`is_being_written`]) holds a shared lock for a moment, so a refusal is retried for about
/// 100 ms first. A file system without locks (some network mounts) is written unlocked.
pub fn lock_exclusive(file: &File, path: &Path) -> Result<(), TraceError> {
    for _ in 0..20 {
        match file.try_lock() {
            Ok(()) | Err(std::fs::TryLockError::Error(_)) => return Ok(()),
            Err(std::fs::TryLockError::WouldBlock) => {
                std::thread::sleep(std::time::Duration::from_millis(5))
            }
        }
    }
    Err(TraceError::Locked {
        path: path.to_path_buf(),
    })
}

/// Whether another process (or another writer of this one) is writing the trace at `path`
/// now: its [`TraceWriter`] holds the file's lock. A trace cut by a killed writer is not
/// locked (the lock ends with the process); neither is a copy of a file being written.
pub fn is_being_written(path: impl AsRef<Path>) -> bool {
    let Ok(file) = File::open(path) else {
        return false;
    };
    matches!(
        file.try_lock_shared(),
        Err(std::fs::TryLockError::WouldBlock)
    )
}

impl<W: Write + Seek> TraceWriter<W> {
    /// Starts a trace in `w` with the default options.
    pub fn new(w: W) -> Result<Self, TraceError> {
        Self::with_options(w, TraceWriterOptions::default())
    }

    /// Starts a trace in `w`: writes the MCAP magic and header and declares the five schemas and
    /// channels.
    pub fn with_options(w: W, options: TraceWriterOptions) -> Result<Self, TraceError> {
        let mcap_options = mcap::WriteOptions::new()
            .compression(options.zstd_level.map(|_| mcap::Compression::Zstd))
            .compression_level(options.zstd_level.unwrap_or(0))
            // Multi-threaded zstd produces different bytes than single-threaded zstd, and the
            // default thread count is the machine's core count: pin it for determinism.
            .compression_threads(0)
            .chunk_size(Some(CHUNK_SIZE))
            .profile("")
            .library(LIBRARY)
            .calculate_chunk_crcs(true)
            .calculate_data_section_crc(true)
            .calculate_summary_section_crc(true);
        let what = "starting the trace";
        let mut mcap = mcap_options.create(w).map_err(mcap_err(what))?;
        let mut channels = [0; Topic::ALL.len()];
        for topic in Topic::ALL {
            let schema = mcap
                .add_schema(topic.schema_name(), SCHEMA_ENCODING, DESCRIPTOR_SET)
                .map_err(mcap_err(what))?;
            channels[topic.index()] = mcap
                .add_channel(schema, topic.name(), MESSAGE_ENCODING, &BTreeMap::new())
                .map_err(mcap_err(what))?;
        }
        Ok(TraceWriter {
            mcap,
            channels,
            options,
            sync: None,
            path: None,
            clock_ns: 0,
            sequence: 0,
            header_written: false,
            open: BTreeMap::new(),
            started: HashSet::new(),
        })
    }

    /// Writes the run header. Must be the first record, and is written once.
    pub fn write_header(&mut self, header: &RunHeader) -> Result<(), TraceError> {
        const CALL: &str = "write_header";
        if self.header_written {
            return Err(out_of_order(
                CALL,
                "the run header is already written".into(),
            ));
        }
        if header.format_version != FORMAT_VERSION {
            return Err(TraceError::UnsupportedVersion {
                found: header.format_version,
                supported: FORMAT_VERSION,
            });
        }
        self.write(Topic::RunHeader, header)?;
        self.header_written = true;
        Ok(())
    }

    /// Starts an episode. Its id must not have been used before in this trace.
    pub fn start_episode(&mut self, start: &EpisodeStart) -> Result<(), TraceError> {
        const CALL: &str = "start_episode";
        self.require_header(CALL)?;
        if self.started.contains(&start.episode_id) {
            return Err(out_of_order(
                CALL,
                format!("episode {} was already started", start.episode_id),
            ));
        }
        self.write(Topic::EpisodeStart, start)?;
        self.started.insert(start.episode_id);
        self.open.insert(start.episode_id, 0);
        Ok(())
    }

    /// Writes one step of an open episode; `step.t` must be the number of steps written for the
    /// episode so far.
    pub fn step(&mut self, step: &Step) -> Result<(), TraceError> {
        const CALL: &str = "step";
        self.require_header(CALL)?;
        let expected = self.steps_written(CALL, step.episode_id)?;
        if step.t != expected {
            return Err(out_of_order(
                CALL,
                format!(
                    "step t={} of episode {}, expected t={expected}",
                    step.t, step.episode_id
                ),
            ));
        }
        self.clock_ns = self.clock_ns.wrapping_add(self.options.step_period_ns);
        self.write(Topic::Step, step)?;
        self.open.insert(step.episode_id, expected + 1);
        Ok(())
    }

    /// Ends an open episode (`end.steps` must equal the number of steps written for it), then
    /// makes everything written so far durable: closes the current chunk, flushes the output
    /// and, for files with [`TraceWriterOptions::sync_each_episode`], syncs it to the disk.
    pub fn end_episode(&mut self, end: &EpisodeEnd) -> Result<(), TraceError> {
        const CALL: &str = "end_episode";
        self.require_header(CALL)?;
        let written = self.steps_written(CALL, end.episode_id)?;
        if end.steps != written {
            return Err(out_of_order(
                CALL,
                format!(
                    "episode {} ends with steps={} but {written} steps were written",
                    end.episode_id, end.steps
                ),
            ));
        }
        self.write(Topic::EpisodeEnd, end)?;
        self.open.remove(&end.episode_id);
        self.flush()
    }

    /// Writes the metrics of an epoch, then makes everything written so far durable, like
    /// [`end_episode`](Self::end_episode).
    pub fn write_metrics(&mut self, metrics: &EpochMetrics) -> Result<(), TraceError> {
        self.require_header("write_metrics")?;
        self.write(Topic::EpochMetrics, metrics)?;
        self.flush()
    }

    /// Closes the current chunk, flushes the output and, for files with
    /// [`TraceWriterOptions::sync_each_episode`], syncs it to the disk.
    pub fn flush(&mut self) -> Result<(), TraceError> {
        self.mcap
            .flush()
            .map_err(named_err(&self.path, "flushing the trace"))?;
        if let Some(file) = &self.sync {
            file.sync_data().map_err(|source| TraceError::Io {
                path: self.path.clone().unwrap_or_default(),
                source,
            })?;
        }
        Ok(())
    }

    /// The output file was renamed to `path` (a resumed trace moved over the old one): errors
    /// name the new path.
    pub fn renamed(&mut self, path: &Path) {
        if self.path.is_some() {
            self.path = Some(path.to_path_buf());
        }
    }

    /// Ids of the episodes started and not ended, in increasing order.
    pub fn open_episodes(&self) -> Vec<u64> {
        self.open.keys().copied().collect()
    }

    /// Writes the summary section, footer and closing magic, flushes (and syncs) the output and
    /// returns it. Episodes still open stay without an end record.
    pub fn finish(mut self) -> Result<W, TraceError> {
        let what = "finishing the trace";
        let path = self.path.take();
        self.mcap.finish().map_err(named_err(&path, what))?;
        let sync = self.sync.take();
        let mut w = self.mcap.into_inner();
        w.flush()
            .map_err(|e| named_err(&path, what)(mcap::McapError::Io(e)))?;
        if let Some(file) = sync {
            file.sync_all().map_err(|source| TraceError::Io {
                path: path.unwrap_or_default(),
                source,
            })?;
        }
        Ok(w)
    }

    fn require_header(&self, call: &'static str) -> Result<(), TraceError> {
        if self.header_written {
            Ok(())
        } else {
            Err(out_of_order(
                call,
                "the run header must be written first".into(),
            ))
        }
    }

    fn steps_written(&self, call: &'static str, episode_id: u64) -> Result<u32, TraceError> {
        self.open
            .get(&episode_id)
            .copied()
            .ok_or_else(|| out_of_order(call, format!("episode {episode_id} is not open")))
    }

    fn write(&mut self, topic: Topic, message: &impl prost::Message) -> Result<(), TraceError> {
        let header = mcap::records::MessageHeader {
            channel_id: self.channels[topic.index()],
            sequence: self.sequence,
            log_time: self.clock_ns,
            publish_time: self.clock_ns,
        };
        self.mcap
            .write_to_known_channel(&header, &message.encode_to_vec())
            .map_err(named_err(&self.path, &format!("writing {}", topic.name())))?;
        self.sequence = self.sequence.wrapping_add(1);
        Ok(())
    }
}

/// [`mcap_err`] with the file's path first, when there is one.
fn named_err(path: &Option<PathBuf>, what: &str) -> impl Fn(mcap::McapError) -> TraceError {
    let what = match path {
        Some(p) => format!("{}: {what}", p.display()),
        None => what.to_string(),
    };
    move |source| TraceError::Mcap {
        what: what.clone(),
        source,
    }
}

fn mcap_err(what: &'static str) -> impl Fn(mcap::McapError) -> TraceError {
    move |source| TraceError::Mcap {
        what: what.to_string(),
        source,
    }
}

fn out_of_order(call: &'static str, reason: String) -> TraceError {
    TraceError::OutOfOrder { call, reason }
}
