//! The low layer of the reader: walks an MCAP file's records from start to end, validates every
//! CRC, decompresses chunks, tolerates truncation, and hands out the messages in file order
//! together with their channel's [`Topic`].
//!
//! The top-level record framing (opcode, length, body) is parsed here, so the offset of every
//! record is known for error messages and the data-section and summary CRCs are computed here
//! with crc32fast. Each complete chunk record is handed to the mcap crate's sans-io
//! [`LinearReader`] with `prevalidate_chunk_crcs`: it decompresses the whole chunk and checks its
//! CRC before yielding any of its records, so a damaged chunk never produces messages.

use std::{
    collections::{BTreeMap, VecDeque},
    io::{self, Read, Seek, SeekFrom},
};

use mcap::{
    records::{op, Record},
    sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions},
    McapError, MAGIC,
};

use super::{
    reader::{DataLoss, Integrity},
    schema::{Topic, MESSAGE_ENCODING, SCHEMA_ENCODING},
    TraceError,
};

/// Opcode and length prefix of every MCAP record.
const PREFIX_LEN: u64 = 9;

/// Largest decompressed chunk (or record inside one) the reader accepts. The writer closes a
/// chunk at every episode end and whenever it passes 1 MiB, so real chunks are far smaller; the
/// limit keeps a damaged length field from allocating unbounded memory.
const MAX_CHUNK_BYTES: usize = 256 << 20;

/// A chunk may claim up to this many times its compressed bytes once decompressed (and at
/// least [`CHUNK_FLOOR_BYTES`]): the mcap crate reserves the claimed size before it
/// decompresses, so the claim must be bounded by the file's own bytes. The writer's chunks
/// (protobuf floats and world snapshots) compress 2 to 5 times.
const MAX_CHUNK_RATIO: u64 = 64;

/// The claim every chunk may make whatever its size: the writer's chunks are at most about
/// 1 MiB uncompressed (one closes when it passes 1 MiB) plus one message.
const CHUNK_FLOOR_BYTES: u64 = 16 << 20;

/// The most bytes a chunk of `compressed` bytes (its record's length) may claim uncompressed.
pub(crate) fn chunk_claim_limit(compressed: u64) -> u64 {
    compressed
        .saturating_mul(MAX_CHUNK_RATIO)
        .max(CHUNK_FLOOR_BYTES)
        .min(MAX_CHUNK_BYTES as u64)
}

/// Body length of a footer record: summary start, summary offset start, summary CRC.
const FOOTER_LEN: usize = 8 + 8 + 4;

/// A message, as found in the file.
pub(crate) struct RawMessage {
    /// 0-based index of the message in the file, over all channels.
    pub index: u64,
    /// The autotelic topic of its channel, or the foreign channel's topic name.
    pub topic: Result<Topic, String>,
    /// The protobuf bytes (empty for foreign messages, which are not kept).
    pub data: Vec<u8>,
}

#[derive(Clone, Debug, PartialEq, Eq)]
struct SchemaInfo {
    name: String,
    encoding: String,
}

#[derive(Clone, Debug, PartialEq, Eq)]
struct ChannelInfo {
    topic: String,
    schema_id: u16,
    message_encoding: String,
    kind: Option<Topic>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Section {
    /// Reading the data section; the next record starts at `Scanner::pos`.
    Data,
    /// Past the data-end record; the summary section starts at this offset.
    Summary { start: u64 },
    /// Finished: footer and closing magic read, a truncation met, or an error returned.
    Done,
}

/// Walks the records of an MCAP file. See the module documentation.
pub(crate) struct Scanner<R> {
    src: R,
    file_len: u64,
    /// Offset of the next top-level record.
    pos: u64,
    /// Whether the file ends with the MCAP magic, like a complete file. Then a record running
    /// past the end is corruption rather than a truncation.
    looks_complete: bool,
    section: Section,
    /// CRC of every byte from the start of the file up to the current record.
    data_crc: crc32fast::Hasher,
    /// CRC of every byte from the start of the summary section up to the current record.
    summary_crc: crc32fast::Hasher,
    schemas: BTreeMap<u16, SchemaInfo>,
    channels: BTreeMap<u16, ChannelInfo>,
    /// Messages of the last chunk read, not yet handed out.
    queue: VecDeque<RawMessage>,
    messages_seen: u64,
    /// The current top-level record, prefix included; reused.
    record: Vec<u8>,
    loss: Option<DataLoss>,
    integrity: Integrity,
}

impl<R: Read + Seek> Scanner<R> {
    /// Checks the magic and prepares to read the first record.
    pub fn new(mut src: R) -> Result<Self, TraceError> {
        let file_len = src
            .seek(SeekFrom::End(0))
            .map_err(|source| TraceError::Read { offset: 0, source })?;
        if file_len == 0 {
            return Err(TraceError::Empty);
        }
        let magic_len = MAGIC.len() as u64;
        let head = read_at(&mut src, 0, file_len.min(2 * magic_len))?;
        let mut scanner = Scanner {
            src,
            file_len,
            pos: magic_len,
            looks_complete: false,
            section: Section::Data,
            data_crc: crc32fast::Hasher::new(),
            summary_crc: crc32fast::Hasher::new(),
            schemas: BTreeMap::new(),
            channels: BTreeMap::new(),
            queue: VecDeque::new(),
            messages_seen: 0,
            record: Vec::new(),
            loss: None,
            integrity: Integrity::default(),
        };
        if file_len < magic_len {
            if MAGIC.starts_with(&head) {
                scanner.pos = 0;
                scanner.truncate("the file ends inside the leading MCAP magic".into());
                return Ok(scanner);
            }
            return Err(TraceError::NotMcap { first_bytes: head });
        }
        if &head[..MAGIC.len()] != MAGIC {
            return Err(TraceError::NotMcap { first_bytes: head });
        }
        if file_len >= 2 * magic_len {
            let tail = read_at(&mut scanner.src, file_len - magic_len, magic_len)?;
            scanner.looks_complete = tail == MAGIC;
        }
        scanner.data_crc.update(MAGIC);
        scanner
            .src
            .seek(SeekFrom::Start(magic_len))
            .map_err(|source| TraceError::Read {
                offset: magic_len,
                source,
            })?;
        Ok(scanner)
    }

    /// The next message of the file, or `None` after the last one (at the end of a complete
    /// file, or at a truncation, see [`Self::loss`]). After an error, returns `None`.
    pub fn next_message(&mut self) -> Result<Option<RawMessage>, TraceError> {
        loop {
            if let Some(message) = self.queue.pop_front() {
                return Ok(Some(message));
            }
            if self.section == Section::Done {
                return Ok(None);
            }
            if let Err(err) = self.next_record() {
                self.section = Section::Done;
                self.queue.clear();
                return Err(err);
            }
        }
    }

    /// Set when the file was cut short; final once [`Self::next_message`] returned `None`.
    pub fn loss(&self) -> Option<&DataLoss> {
        self.loss.as_ref()
    }

    /// What was validated so far.
    pub fn integrity(&self) -> &Integrity {
        &self.integrity
    }

    /// Topic names of every channel declared so far, in channel-id order.
    pub fn topics(&self) -> Vec<String> {
        self.channels.values().map(|c| c.topic.clone()).collect()
    }

    /// Whether an autotelic channel was declared so far.
    pub fn has_autotelic_channel(&self) -> bool {
        self.channels.values().any(|c| c.kind.is_some())
    }

    /// Reads and processes the top-level record at `self.pos`.
    fn next_record(&mut self) -> Result<(), TraceError> {
        let offset = self.pos;
        let remaining = self.file_len - offset;
        if remaining < PREFIX_LEN {
            let reason = match (remaining, self.section) {
                (0, Section::Data) => {
                    "the file ends without a data-end record, summary or footer".to_string()
                }
                (0, _) => "the file ends without a footer".to_string(),
                (n, _) => format!("the file ends {n} bytes into a record prefix"),
            };
            return self.truncate_or_corrupt(reason);
        }
        let mut prefix = [0u8; PREFIX_LEN as usize];
        self.read_exact(&mut prefix)?;
        let opcode = prefix[0];
        let mut len_bytes = [0u8; 8];
        len_bytes.copy_from_slice(&prefix[1..]);
        let len = u64::from_le_bytes(len_bytes);
        let available = remaining - PREFIX_LEN;
        if len > available {
            let what = if opcode == op::CHUNK {
                "chunk"
            } else {
                "record"
            };
            let reason = format!(
                "the file ends inside a {what} (opcode {opcode:#04x}): it claims {len} bytes, \
                 {available} remain"
            );
            return self.truncate_or_corrupt(reason);
        }
        self.record.clear();
        self.record.extend_from_slice(&prefix);
        let body_offset = offset + PREFIX_LEN;
        let got = (&mut self.src)
            .take(len)
            .read_to_end(&mut self.record)
            .map_err(|source| TraceError::Read {
                offset: body_offset,
                source,
            })?;
        if got as u64 != len {
            return Err(TraceError::Read {
                offset: body_offset + got as u64,
                source: io::Error::new(io::ErrorKind::UnexpectedEof, "the file shrank"),
            });
        }
        self.pos = body_offset + len;

        match (self.section, opcode) {
            (Section::Data, op::FOOTER) => Err(TraceError::Corrupt {
                offset,
                reason: "footer without a data-end record before it".into(),
            }),
            (_, op::FOOTER) => self.footer(offset),
            (Section::Data, op::DATA_END) => self.data_end(offset),
            (Section::Data, _) => {
                self.data_crc.update(&self.record);
                self.data_record(opcode, offset)
            }
            (Section::Summary { .. }, _) => {
                // Summary records (repeated schemas and channels, statistics, indexes) only
                // duplicate the data section; they are covered by the summary CRC.
                self.summary_crc.update(&self.record);
                Ok(())
            }
            (Section::Done, _) => Ok(()),
        }
    }

    /// The data-end record: checks the data-section CRC and starts the summary section.
    fn data_end(&mut self, offset: u64) -> Result<(), TraceError> {
        let body = &self.record[PREFIX_LEN as usize..];
        let saved = le_u32(body, 0).ok_or_else(|| TraceError::Corrupt {
            offset,
            reason: format!("data-end record of {} bytes, expected 4", body.len()),
        })?;
        let calculated = self.data_crc.clone().finalize();
        if saved != 0 {
            if saved != calculated {
                return Err(TraceError::BadCrc {
                    what: format!("data section (bytes 0..{offset})"),
                    saved,
                    calculated,
                });
            }
            self.integrity.data_section_crc_checked = true;
        }
        self.section = Section::Summary { start: self.pos };
        self.summary_crc = crc32fast::Hasher::new();
        Ok(())
    }

    /// The footer: checks the summary CRC and the closing magic, and ends the walk.
    fn footer(&mut self, offset: u64) -> Result<(), TraceError> {
        let body = &self.record[PREFIX_LEN as usize..];
        if body.len() < FOOTER_LEN {
            return Err(TraceError::Corrupt {
                offset,
                reason: format!("footer of {} bytes, expected {FOOTER_LEN}", body.len()),
            });
        }
        let saved = le_u32(body, 16).unwrap_or(0);
        // Only reached in the summary section (a footer in the data section is an error).
        let start = match self.section {
            Section::Summary { start } => start,
            Section::Data | Section::Done => offset,
        };
        // The summary CRC covers the summary section and the footer up to its CRC field.
        let mut hasher = self.summary_crc.clone();
        hasher.update(&self.record[..PREFIX_LEN as usize + 16]);
        let calculated = hasher.finalize();
        if saved != 0 {
            if saved != calculated {
                return Err(TraceError::BadCrc {
                    what: format!("summary section (bytes {start}..{})", self.pos),
                    saved,
                    calculated,
                });
            }
            self.integrity.summary_crc_checked = true;
        }
        self.section = Section::Done;

        let magic_len = MAGIC.len() as u64;
        let rest = self.file_len - self.pos;
        let tail = read_at(&mut self.src, self.pos, rest.min(magic_len))?;
        if rest < magic_len && MAGIC.starts_with(&tail) {
            self.truncate("the file ends inside the closing MCAP magic".into());
            return Ok(());
        }
        if tail != MAGIC {
            return Err(TraceError::Corrupt {
                offset: self.pos,
                reason: "the footer is not followed by the closing MCAP magic".into(),
            });
        }
        if rest > magic_len {
            return Err(TraceError::Corrupt {
                offset: self.pos + magic_len,
                reason: format!("{} bytes after the closing MCAP magic", rest - magic_len),
            });
        }
        self.integrity.complete = true;
        Ok(())
    }

    /// A record of the data section other than the data end.
    fn data_record(&mut self, opcode: u8, offset: u64) -> Result<(), TraceError> {
        match opcode {
            op::CHUNK => self.chunk(offset),
            // Schemas, channels and messages outside chunks (unchunked files).
            op::SCHEMA | op::CHANNEL | op::MESSAGE => {
                check_lengths(opcode, &self.record[PREFIX_LEN as usize..])
                    .map_err(|reason| TraceError::Corrupt { offset, reason })?;
                let record = std::mem::take(&mut self.record);
                let result = mcap::parse_record(opcode, &record[PREFIX_LEN as usize..])
                    .map_err(|source| TraceError::Mcap {
                        what: format!("record at offset {offset}"),
                        source,
                    })
                    .and_then(|parsed| self.inner_record(parsed, offset));
                self.record = record;
                result
            }
            // The header, message indexes, attachments, metadata and unknown records carry
            // nothing a trace needs.
            _ => Ok(()),
        }
    }

    /// A complete chunk record: decompress it, check its CRC, then take its records.
    fn chunk(&mut self, offset: u64) -> Result<(), TraceError> {
        self.integrity.chunks += 1;
        // The chunk header: start time, end time, uncompressed size, then the CRC.
        if le_u32(&self.record, PREFIX_LEN as usize + 24).is_some_and(|crc| crc != 0) {
            self.integrity.chunk_crcs_checked += 1;
        }
        let what = || format!("chunk at offset {offset}");
        // The claimed uncompressed size, checked against the chunk's own bytes before the mcap
        // crate allocates it (a damaged or hostile field claiming gigabytes).
        let body_len = (self.record.len() as u64).saturating_sub(PREFIX_LEN);
        let limit = chunk_claim_limit(body_len);
        if let Some(claimed) = le_u64(&self.record, PREFIX_LEN as usize + 16) {
            if claimed > limit {
                return Err(TraceError::Corrupt {
                    offset,
                    reason: format!(
                        "the chunk claims {claimed} bytes uncompressed from a record of \
                         {body_len} bytes, more than the {limit} this reader accepts \
                         ({MAX_CHUNK_RATIO}x its bytes, at least {CHUNK_FLOOR_BYTES})"
                    ),
                });
            }
        }
        // The compression name's length (after the start and end times, the uncompressed size
        // and its CRC: byte 28 of the body), checked before the mcap crate reserves it.
        check_string(&self.record[PREFIX_LEN as usize..], 28).map_err(|reason| {
            TraceError::Corrupt {
                offset,
                reason: format!("the chunk's compression name: {reason}"),
            }
        })?;
        let mut reader = LinearReader::new_with_options(
            LinearReaderOptions::default()
                .with_skip_start_magic(true)
                .with_skip_end_magic(true)
                .with_validate_chunk_crcs(true)
                .with_prevalidate_chunk_crcs(true)
                .with_record_length_limit(limit as usize),
        );
        reader
            .insert(self.record.len())
            .copy_from_slice(&self.record);
        reader.notify_read(self.record.len());
        while let Some(event) = reader.next_event() {
            match event {
                Ok(LinearReadEvent::ReadRequest(_)) => {
                    // The whole record was handed over already: signal the end of the input.
                    reader.notify_read(0);
                }
                Ok(LinearReadEvent::Record { opcode, .. })
                    if !matches!(opcode, op::SCHEMA | op::CHANNEL | op::MESSAGE) =>
                {
                    // Only schemas, channels and messages belong in a chunk (MCAP's spec); any
                    // other record there carries nothing a trace needs and is not parsed (a
                    // nested chunk's header would be, with its claimed lengths).
                }
                Ok(LinearReadEvent::Record { opcode, data }) => {
                    check_lengths(opcode, data).map_err(|reason| TraceError::Corrupt {
                        offset,
                        reason: format!("in the chunk: {reason}"),
                    })?;
                    let parsed = mcap::parse_record(opcode, data)
                        .map_err(|source| TraceError::BadChunk { offset, source })?;
                    self.inner_record(parsed, offset)?;
                }
                Err(McapError::BadChunkCrc { saved, calculated }) => {
                    return Err(TraceError::BadCrc {
                        what: what(),
                        saved,
                        calculated,
                    });
                }
                Err(source) => return Err(TraceError::BadChunk { offset, source }),
            }
        }
        Ok(())
    }

    /// A schema, channel or message record, from a chunk or from the data section.
    fn inner_record(&mut self, record: Record<'_>, offset: u64) -> Result<(), TraceError> {
        match record {
            Record::Schema { header, .. } => {
                if header.id == 0 {
                    return Err(TraceError::Corrupt {
                        offset,
                        reason: format!("schema {:?} has the reserved id 0", header.name),
                    });
                }
                let info = SchemaInfo {
                    name: header.name,
                    encoding: header.encoding,
                };
                define(&mut self.schemas, header.id, info, "schema", offset)
            }
            Record::Channel(channel) => {
                let kind = Topic::from_name(&channel.topic);
                if let Some(topic) = kind {
                    self.check_channel(topic, &channel)?;
                }
                let info = ChannelInfo {
                    topic: channel.topic,
                    schema_id: channel.schema_id,
                    message_encoding: channel.message_encoding,
                    kind,
                };
                define(&mut self.channels, channel.id, info, "channel", offset)
            }
            Record::Message { header, data } => {
                let index = self.messages_seen;
                self.messages_seen += 1;
                let channel =
                    self.channels
                        .get(&header.channel_id)
                        .ok_or_else(|| TraceError::Corrupt {
                            offset,
                            reason: format!(
                                "message #{index} is on channel {}, which is not declared",
                                header.channel_id
                            ),
                        })?;
                let message = match channel.kind {
                    Some(topic) => RawMessage {
                        index,
                        topic: Ok(topic),
                        data: data.into_owned(),
                    },
                    None => {
                        self.integrity.foreign_messages += 1;
                        RawMessage {
                            index,
                            topic: Err(channel.topic.clone()),
                            data: Vec::new(),
                        }
                    }
                };
                self.queue.push_back(message);
                Ok(())
            }
            _ => Ok(()),
        }
    }

    /// An autotelic topic must use its protobuf schema.
    fn check_channel(
        &self,
        topic: Topic,
        channel: &mcap::records::Channel,
    ) -> Result<(), TraceError> {
        let schema = self.schemas.get(&channel.schema_id);
        let ok = channel.message_encoding == MESSAGE_ENCODING
            && schema
                .is_some_and(|s| s.name == topic.schema_name() && s.encoding == SCHEMA_ENCODING);
        if ok {
            return Ok(());
        }
        let found = match schema {
            Some(s) => format!(
                "schema {:?} ({:?} schema, {:?} messages)",
                s.name, s.encoding, channel.message_encoding
            ),
            None => format!(
                "undeclared schema id {} ({:?} messages)",
                channel.schema_id, channel.message_encoding
            ),
        };
        Err(TraceError::SchemaMismatch {
            topic: channel.topic.clone(),
            expected: format!(
                "schema {:?} ({SCHEMA_ENCODING:?} schema, {MESSAGE_ENCODING:?} messages)",
                topic.schema_name()
            ),
            found,
        })
    }

    /// Stops at a truncation, or fails if the file looks complete (ends with the magic) and so
    /// cannot have been cut.
    fn truncate_or_corrupt(&mut self, reason: String) -> Result<(), TraceError> {
        if self.looks_complete {
            return Err(TraceError::Corrupt {
                offset: self.pos,
                reason: format!("{reason}, yet the file ends with the MCAP magic"),
            });
        }
        self.truncate(reason);
        Ok(())
    }

    /// Records a truncation at `self.pos` and ends the walk.
    fn truncate(&mut self, reason: String) {
        self.loss = Some(DataLoss {
            file_len: self.file_len,
            valid_up_to: self.pos,
            data_section_complete: self.section != Section::Data,
            reason,
            incomplete_episodes: Vec::new(),
        });
        self.section = Section::Done;
    }

    fn read_exact(&mut self, buf: &mut [u8]) -> Result<(), TraceError> {
        let offset = self.pos;
        self.src
            .read_exact(buf)
            .map_err(|source| TraceError::Read { offset, source })
    }
}

/// Adds a schema or channel definition; a redefinition must be identical.
fn define<T: PartialEq>(
    map: &mut BTreeMap<u16, T>,
    id: u16,
    info: T,
    kind: &str,
    offset: u64,
) -> Result<(), TraceError> {
    match map.get(&id) {
        Some(existing) if *existing != info => Err(TraceError::Corrupt {
            offset,
            reason: format!("{kind} {id} is redefined differently"),
        }),
        Some(_) => Ok(()),
        None => {
            map.insert(id, info);
            Ok(())
        }
    }
}

/// Reads `len` bytes at `offset` and leaves the source positioned after them.
fn read_at<R: Read + Seek>(src: &mut R, offset: u64, len: u64) -> Result<Vec<u8>, TraceError> {
    let read_err = |source| TraceError::Read { offset, source };
    src.seek(SeekFrom::Start(offset)).map_err(read_err)?;
    let mut buf = Vec::new();
    src.take(len).read_to_end(&mut buf).map_err(read_err)?;
    Ok(buf)
}

/// The little-endian `u32` at `at`, if `bytes` is long enough.
fn le_u32(bytes: &[u8], at: usize) -> Option<u32> {
    let end = at.checked_add(4)?;
    let field: [u8; 4] = bytes.get(at..end)?.try_into().ok()?;
    Some(u32::from_le_bytes(field))
}

/// The little-endian `u64` at `at`, if `bytes` is long enough.
fn le_u64(bytes: &[u8], at: usize) -> Option<u64> {
    let end = at.checked_add(8)?;
    let field: [u8; 8] = bytes.get(at..end)?.try_into().ok()?;
    Some(u64::from_le_bytes(field))
}

/// Checks the length prefixes inside a schema, channel or message record's `body` against the
/// body's bytes, before the mcap crate parses it: it reserves a string's or a byte array's
/// claimed length before reading it, so a damaged prefix claiming gigabytes would allocate
/// them.
fn check_lengths(opcode: u8, body: &[u8]) -> Result<(), String> {
    let record = match opcode {
        op::SCHEMA => "schema",
        op::CHANNEL => "channel",
        _ => return Ok(()),
    };
    let err = |what: &str, e: String| format!("{record} record's {what}: {e}");
    match opcode {
        op::SCHEMA => {
            // id, name, encoding, data.
            let at = check_string(body, 2).map_err(|e| err("name", e))?;
            let at = check_string(body, at).map_err(|e| err("encoding", e))?;
            check_string(body, at).map_err(|e| err("data", e))?;
        }
        _ => {
            // id, schema id, topic, message encoding, metadata (a byte length, then key and
            // value strings).
            let at = check_string(body, 4).map_err(|e| err("topic", e))?;
            let at = check_string(body, at).map_err(|e| err("message encoding", e))?;
            let end = check_string(body, at).map_err(|e| err("metadata", e))?;
            let mut entry = at + 4;
            while entry < end {
                entry = check_string(&body[..end], entry).map_err(|e| err("metadata key", e))?;
                entry = check_string(&body[..end], entry).map_err(|e| err("metadata value", e))?;
            }
        }
    }
    Ok(())
}

/// Checks the `u32` length prefix at `at` in `bytes` and the bytes it claims; returns the
/// offset after them.
fn check_string(bytes: &[u8], at: usize) -> Result<usize, String> {
    let len = le_u32(bytes, at).ok_or_else(|| format!("no length at byte {at}"))? as usize;
    let start = at + 4;
    let left = bytes.len() - start;
    if len > left {
        return Err(format!("claims {len} bytes, {left} remain"));
    }
    Ok(start + len)
}
