//! Reading traces: [`read_trace`], [`read_trace_file`] and the streaming [`TraceReader`].

use std::{
    collections::{BTreeMap, HashSet, VecDeque},
    fs::File,
    io::{BufReader, Cursor, Read, Seek},
    path::Path,
};

use super::{
    pb::{EpisodeEnd, EpisodeStart, EpochMetrics, RunHeader, Step},
    scan::{RawMessage, Scanner},
    schema::{Topic, FORMAT_VERSION},
    TraceError,
};

/// One decoded record of a trace.
#[derive(Clone, Debug, PartialEq)]
pub enum TraceRecord {
    Header(RunHeader),
    EpisodeStart(EpisodeStart),
    Step(Step),
    EpisodeEnd(EpisodeEnd),
    EpochMetrics(EpochMetrics),
}

/// An episode: its start, its steps in order, and its end if the trace has it.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Episode {
    pub start: EpisodeStart,
    pub steps: Vec<Step>,
    /// `None` when the trace stops before the episode's end: the file was cut (see
    /// [`DataLoss`]) or the writer finished with the episode still open.
    pub end: Option<EpisodeEnd>,
}

/// A whole trace, decoded.
#[derive(Clone, Debug, PartialEq)]
pub struct Trace {
    pub header: RunHeader,
    /// Episodes in the order of their start records.
    pub episodes: Vec<Episode>,
    /// Epoch metrics in file order.
    pub metrics: Vec<EpochMetrics>,
    /// Set when the file was cut short; everything before the cut is in the fields above.
    pub loss: Option<DataLoss>,
    /// What was validated.
    pub integrity: Integrity,
}

/// Describes where and how a truncated file was cut.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct DataLoss {
    /// Length of the file.
    pub file_len: u64,
    /// Offset of the first byte not used: every record before it was read and validated, and
    /// the bytes from it to the end (an incomplete record, for example the chunk being written
    /// when the writer was killed) are ignored.
    pub valid_up_to: u64,
    /// Whether the whole data section was read, so that only the summary, footer or closing
    /// magic are missing and no record is lost.
    pub data_section_complete: bool,
    /// The cut, in words.
    pub reason: String,
    /// Episodes started but not ended in the readable part, in the order of their starts.
    pub incomplete_episodes: Vec<u64>,
}

impl DataLoss {
    /// Number of bytes after the last complete record.
    pub fn lost_bytes(&self) -> u64 {
        self.file_len.saturating_sub(self.valid_up_to)
    }
}

/// What the reader validated.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Integrity {
    /// Chunks read.
    pub chunks: u64,
    /// Chunks whose CRC was present and checked (a CRC of 0 means "not computed" in MCAP).
    pub chunk_crcs_checked: u64,
    /// Whether the data-section CRC was present and checked.
    pub data_section_crc_checked: bool,
    /// Whether the summary-section CRC was present and checked.
    pub summary_crc_checked: bool,
    /// Whether the file is complete: footer and closing magic read.
    pub complete: bool,
    /// Messages on channels other than the five autotelic ones, skipped.
    pub foreign_messages: u64,
}

/// Reads a whole trace held in memory.
///
/// Validates the MCAP magic and every CRC, and tolerates truncation: a file cut anywhere gives
/// the records of every complete chunk before the cut and [`Trace::loss`]. See
/// [`TraceReader`] for the checks on the records.
pub fn read_trace(bytes: &[u8]) -> Result<Trace, TraceError> {
    TraceReader::from_bytes(bytes)?.read_all()
}

/// Reads a whole trace file; see [`read_trace`].
pub fn read_trace_file(path: impl AsRef<Path>) -> Result<Trace, TraceError> {
    TraceReader::open(path)?.read_all()
}

/// Streams the records of a trace, one chunk in memory at a time.
///
/// Opening the reader reads up to the first message, which must be the run header with a
/// supported format version. The records after it are checked as they are read: every
/// episode id starts once, steps belong to an open episode and come with t = 0, 1, 2, ..., and an
/// episode end matches the number of steps read.
pub struct TraceReader<R> {
    scanner: Scanner<R>,
    header: RunHeader,
    grouper: Grouper,
}

impl<'a> TraceReader<Cursor<&'a [u8]>> {
    /// A reader over a trace held in memory.
    pub fn from_bytes(bytes: &'a [u8]) -> Result<Self, TraceError> {
        Self::new(Cursor::new(bytes))
    }
}

impl TraceReader<BufReader<File>> {
    /// A reader over a trace file.
    pub fn open(path: impl AsRef<Path>) -> Result<Self, TraceError> {
        let path = path.as_ref();
        let file = File::open(path).map_err(|source| TraceError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::new(BufReader::new(file))
    }
}

impl<R: Read + Seek> TraceReader<R> {
    /// A reader over any seekable source (the length and the closing magic are looked up
    /// first).
    pub fn new(src: R) -> Result<Self, TraceError> {
        let mut scanner = Scanner::new(src)?;
        let header = match scanner.next_message()? {
            Some(RawMessage {
                topic: Ok(Topic::RunHeader),
                index,
                data,
            }) => decode::<RunHeader>(Topic::RunHeader, index, &data)?,
            Some(RawMessage {
                topic: Ok(topic), ..
            }) => {
                return Err(TraceError::NoHeader {
                    found: format!("a {} message", topic.name()),
                })
            }
            Some(RawMessage {
                topic: Err(foreign),
                ..
            }) => {
                if !scanner.has_autotelic_channel() {
                    return Err(TraceError::NotAnAutotelicTrace {
                        topics: scanner.topics(),
                    });
                }
                return Err(TraceError::NoHeader {
                    found: format!("a message on the foreign topic {foreign}"),
                });
            }
            None => {
                let topics = scanner.topics();
                let truncated = scanner.loss().map(|loss| loss.reason.clone());
                if !scanner.has_autotelic_channel() && (truncated.is_none() || !topics.is_empty()) {
                    return Err(TraceError::NotAnAutotelicTrace { topics });
                }
                return Err(match truncated {
                    Some(reason) => TraceError::CutBeforeHeader { reason },
                    None => TraceError::NoHeader {
                        found: "the end of the file".into(),
                    },
                });
            }
        };
        if header.format_version != FORMAT_VERSION {
            return Err(TraceError::UnsupportedVersion {
                found: header.format_version,
                supported: FORMAT_VERSION,
            });
        }
        Ok(TraceReader {
            scanner,
            header,
            grouper: Grouper::default(),
        })
    }

    /// The run header.
    pub fn header(&self) -> &RunHeader {
        &self.header
    }

    /// The next record after the header, in file order; `None` at the end of the readable data.
    /// After an error, returns `None`.
    pub fn next_record(&mut self) -> Result<Option<TraceRecord>, TraceError> {
        self.next_indexed().map(|r| r.map(|(_, record)| record))
    }

    /// Set when the file was cut short; final once [`Self::next_record`] returned `None`.
    pub fn loss(&self) -> Option<&DataLoss> {
        self.scanner.loss()
    }

    /// What was validated so far.
    pub fn integrity(&self) -> &Integrity {
        self.scanner.integrity()
    }

    /// Streams the episodes instead of the records.
    pub fn episodes(self) -> EpisodeStream<R> {
        EpisodeStream {
            reader: self,
            metrics: Vec::new(),
            leftover: VecDeque::new(),
            loss: None,
            done: false,
        }
    }

    /// Reads every remaining record into a [`Trace`].
    pub fn read_all(mut self) -> Result<Trace, TraceError> {
        let mut episodes = Vec::new();
        let mut metrics = Vec::new();
        while let Some((index, record)) = self.next_indexed()? {
            match record {
                TraceRecord::EpochMetrics(m) => metrics.push(m),
                record => episodes.extend(self.grouper.push(index, record)?),
            }
        }
        let open = self.grouper.take_open();
        let loss = self.final_loss(&open);
        episodes.extend(open);
        episodes.sort_by_key(|&(order, _)| order);
        Ok(Trace {
            header: self.header,
            episodes: episodes.into_iter().map(|(_, e)| e).collect(),
            metrics,
            loss,
            integrity: self.scanner.integrity().clone(),
        })
    }

    /// The scanner's loss, completed with the episodes left open.
    fn final_loss(&self, open: &[(u64, Episode)]) -> Option<DataLoss> {
        self.scanner.loss().map(|loss| DataLoss {
            incomplete_episodes: open.iter().map(|(_, e)| e.start.episode_id).collect(),
            ..loss.clone()
        })
    }

    fn next_indexed(&mut self) -> Result<Option<(u64, TraceRecord)>, TraceError> {
        while let Some(message) = self.scanner.next_message()? {
            let RawMessage { index, topic, data } = message;
            let Ok(topic) = topic else {
                continue; // a foreign channel
            };
            let record = match topic {
                Topic::RunHeader => {
                    return Err(TraceError::InvalidTrace {
                        index,
                        reason: "a second /run/header record".into(),
                    })
                }
                Topic::EpisodeStart => TraceRecord::EpisodeStart(decode(topic, index, &data)?),
                Topic::Step => TraceRecord::Step(decode(topic, index, &data)?),
                Topic::EpisodeEnd => TraceRecord::EpisodeEnd(decode(topic, index, &data)?),
                Topic::EpochMetrics => TraceRecord::EpochMetrics(decode(topic, index, &data)?),
            };
            return Ok(Some((index, record)));
        }
        Ok(None)
    }
}

/// Iterator over the episodes of a trace, yielding each one when its end record is read, then,
/// at the end of the readable data, the episodes left open (in the order of their starts).
/// Holds only the current chunk's messages and the open episodes in memory. Epoch metrics are
/// collected on the side, see [`Self::metrics`].
pub struct EpisodeStream<R> {
    reader: TraceReader<R>,
    metrics: Vec<EpochMetrics>,
    leftover: VecDeque<Episode>,
    loss: Option<DataLoss>,
    done: bool,
}

impl<R: Read + Seek> EpisodeStream<R> {
    /// The run header.
    pub fn header(&self) -> &RunHeader {
        self.reader.header()
    }

    /// The epoch metrics read so far, in file order.
    pub fn metrics(&self) -> &[EpochMetrics] {
        &self.metrics
    }

    /// Set when the file was cut short; final (with its incomplete episodes) once the iterator
    /// returned `None`.
    pub fn loss(&self) -> Option<&DataLoss> {
        self.loss.as_ref().or(self.reader.loss())
    }

    /// What was validated so far.
    pub fn integrity(&self) -> &Integrity {
        self.reader.integrity()
    }

    fn advance(&mut self) -> Result<Option<Episode>, TraceError> {
        while let Some((index, record)) = self.reader.next_indexed()? {
            match record {
                TraceRecord::EpochMetrics(m) => self.metrics.push(m),
                record => {
                    if let Some((_, episode)) = self.reader.grouper.push(index, record)? {
                        return Ok(Some(episode));
                    }
                }
            }
        }
        let open = self.reader.grouper.take_open();
        self.loss = self.reader.final_loss(&open);
        self.leftover = open.into_iter().map(|(_, e)| e).collect();
        self.done = true;
        Ok(self.leftover.pop_front())
    }
}

impl<R: Read + Seek> Iterator for EpisodeStream<R> {
    type Item = Result<Episode, TraceError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return self.leftover.pop_front().map(Ok);
        }
        match self.advance() {
            Ok(episode) => episode.map(Ok),
            Err(err) => {
                self.done = true;
                Some(Err(err))
            }
        }
    }
}

/// Groups episode records into [`Episode`]s and checks their order.
#[derive(Default)]
struct Grouper {
    /// Open episodes by id, with the order of their start among all episodes.
    open: BTreeMap<u64, (u64, Episode)>,
    /// Every episode id started so far.
    started: HashSet<u64>,
}

impl Grouper {
    /// Takes one episode record (not the header or metrics); returns the episode it completes,
    /// with its start order.
    fn push(
        &mut self,
        index: u64,
        record: TraceRecord,
    ) -> Result<Option<(u64, Episode)>, TraceError> {
        let invalid = |reason: String| TraceError::InvalidTrace { index, reason };
        match record {
            TraceRecord::EpisodeStart(start) => {
                let id = start.episode_id;
                if !self.started.insert(id) {
                    return Err(invalid(format!("episode {id} starts a second time")));
                }
                let order = self.started.len() as u64;
                let episode = Episode {
                    start,
                    steps: Vec::new(),
                    end: None,
                };
                self.open.insert(id, (order, episode));
                Ok(None)
            }
            TraceRecord::Step(step) => {
                let id = step.episode_id;
                let Some((_, episode)) = self.open.get_mut(&id) else {
                    return Err(invalid(format!(
                        "a step of episode {id}, which is not open"
                    )));
                };
                let expected = episode.steps.len();
                if step.t as usize != expected {
                    return Err(invalid(format!(
                        "step t={} of episode {id}, expected t={expected}",
                        step.t
                    )));
                }
                episode.steps.push(step);
                Ok(None)
            }
            TraceRecord::EpisodeEnd(end) => {
                let id = end.episode_id;
                let Some((order, mut episode)) = self.open.remove(&id) else {
                    return Err(invalid(format!(
                        "the end of episode {id}, which is not open"
                    )));
                };
                if end.steps as usize != episode.steps.len() {
                    return Err(invalid(format!(
                        "episode {id} ends with steps={} after {} step records",
                        end.steps,
                        episode.steps.len()
                    )));
                }
                episode.end = Some(end);
                Ok(Some((order, episode)))
            }
            TraceRecord::Header(_) | TraceRecord::EpochMetrics(_) => Ok(None),
        }
    }

    /// Removes the open episodes, in the order of their starts.
    fn take_open(&mut self) -> Vec<(u64, Episode)> {
        let mut open: Vec<_> = std::mem::take(&mut self.open).into_values().collect();
        open.sort_by_key(|&(order, _)| order);
        open
    }
}

fn decode<M: prost::Message + Default>(
    topic: Topic,
    index: u64,
    data: &[u8],
) -> Result<M, TraceError> {
    M::decode(data).map_err(|source| TraceError::Decode {
        topic: topic.name(),
        index,
        source,
    })
}
