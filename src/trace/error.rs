//! The error type of the trace writer and reader.

use std::path::PathBuf;

/// The mcap crate's error in words, with the IO error it wraps (a full disk says so).
fn mcap_message(e: &mcap::McapError) -> String {
    match e {
        mcap::McapError::Io(io) => io.to_string(),
        e => e.to_string(),
    }
}

/// Everything that can go wrong writing or reading a trace. Each message is one line and names
/// the failing values.
#[derive(Debug, thiserror::Error)]
pub enum TraceError {
    /// Opening, creating or syncing a file failed.
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// Reading the trace's bytes failed at this offset.
    #[error("read failed at byte {offset}: {source}")]
    Read {
        offset: u64,
        #[source]
        source: std::io::Error,
    },
    /// The input has no bytes at all.
    #[error("the trace is empty (0 bytes)")]
    Empty,
    /// The input does not start with the MCAP magic.
    #[error("not an MCAP file: it starts with [{}], not the MCAP magic", crate::hex(.first_bytes, " "))]
    NotMcap { first_bytes: Vec<u8> },
    /// A stored CRC does not match the bytes it covers.
    #[error("CRC mismatch in {what}: saved {saved:08x}, calculated {calculated:08x}")]
    BadCrc {
        /// What the CRC covers, for example `chunk at offset 1234`.
        what: String,
        saved: u32,
        calculated: u32,
    },
    /// The MCAP structure is damaged in a way a truncation cannot explain.
    #[error("corrupt MCAP at byte {offset}: {reason}")]
    Corrupt { offset: u64, reason: String },
    /// A chunk whose CRC was absent or right failed to decompress or parse: damaged data.
    #[error("damaged chunk at offset {offset}: {source}")]
    BadChunk {
        offset: u64,
        #[source]
        source: mcap::McapError,
    },
    /// The mcap crate failed on a record (decompression, parsing) or while writing.
    #[error("{what}: {}", mcap_message(source))]
    Mcap {
        /// Where or what, for example `chunk at offset 1234` or `writing /episode/step`.
        what: String,
        #[source]
        source: mcap::McapError,
    },
    /// The file is valid MCAP but carries no autotelic channel.
    #[error("not an autotelic trace: no autotelic channel among the topics {topics:?}")]
    NotAnAutotelicTrace { topics: Vec<String> },
    /// An autotelic topic is declared with another schema or encoding than the format's.
    #[error("channel {topic} should carry {expected}, found {found}")]
    SchemaMismatch {
        topic: String,
        expected: String,
        found: String,
    },
    /// The run header's format version is not the one this crate supports.
    #[error("unsupported trace format version {found} (this build supports version {supported})")]
    UnsupportedVersion { found: u32, supported: u32 },
    /// A message's bytes are not a valid protobuf encoding of its topic's message.
    #[error("cannot decode message #{index} on {topic}: {source}")]
    Decode {
        topic: &'static str,
        /// 0-based index of the message in the file, over all channels.
        index: u64,
        #[source]
        source: prost::DecodeError,
    },
    /// The first message of the file is not a run header.
    #[error("the trace has no run header: the first record is {found}")]
    NoHeader {
        /// What came instead, for example `a /episode/step message` or `the end of the file`.
        found: String,
    },
    /// The file is an MCAP file cut before its run header was complete (a writer killed, or
    /// out of space, within its first episode): data loss with nothing left to verify.
    #[error(
        "the file was cut before its run header was complete, so nothing can be verified: {reason}"
    )]
    CutBeforeHeader { reason: String },
    /// The records contradict the format's rules (a step of an episode that is not open, a
    /// second run header, ...).
    #[error("invalid trace at message #{index}: {reason}")]
    InvalidTrace { index: u64, reason: String },
    /// Another process holds the file's write lock: it is writing this trace now.
    #[error(
        "{}: another process is writing this trace now (it holds the file's lock); wait for it \
         to end, or choose another file",
        path.display()
    )]
    Locked { path: PathBuf },
    /// A writer method was called out of order (a step before its episode's start, ...).
    #[error("{call}: {reason}")]
    OutOfOrder { call: &'static str, reason: String },
}
