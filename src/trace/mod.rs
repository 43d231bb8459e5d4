//! Trace records, writer and reader.
//!
//! A trace is an MCAP file recording a run bit for bit: the run header, every episode (its start
//! with the initial world snapshot, every step, its end) and the per-epoch metrics. The format
//! is defined in `schemas/autotelic.proto`, the single source of truth; the build script
//! compiles it into the types of [`pb`] and into the binary descriptor [`DESCRIPTOR_SET`].
//!
//! # File layout
//!
//! Five channels ([`Topic`]): `/run/header`, `/episode/start`, `/episode/step`, `/episode/end`,
//! `/epoch/metrics`. Message encoding `protobuf`; each channel's schema is named after its
//! message (`autotelic.trace.v1.Step`, ...), with schema encoding `protobuf` and the binary
//! `FileDescriptorSet` as data, so Foxglove and the `mcap` CLI decode traces without this
//! crate. Floats are protobuf `float`s (fixed 32-bit IEEE 754): every bit pattern round-trips.
//!
//! Chunks are zstd-compressed, and every CRC the format has is written: each chunk's, the data
//! section's and the summary section's. Message times are a logical clock (each step advances
//! it by [`TraceWriterOptions::step_period_ns`]), never the wall clock, and the MCAP header's
//! library string is fixed ([`LIBRARY`]): the same records give byte-identical files.
//!
//! # Durability and truncation
//!
//! [`TraceWriter::end_episode`] closes the chunk and flushes (and by default syncs) the file,
//! so a killed writer loses at most the episodes in flight. The reader walks the records from
//! the start; a file cut anywhere yields every record of the complete chunks before the cut,
//! plus a [`DataLoss`] saying where and what was cut. Damage that a cut cannot explain (a CRC
//! mismatch, a bad record inside a chunk, bytes after the closing magic) is an error.

mod error;
mod reader;
pub mod rollout;
mod scan;
mod schema;
mod writer;

#[cfg(test)]
mod tests;

/// The Rust types generated from `schemas/autotelic.proto` (package `autotelic.trace.v1`).
#[allow(clippy::all, missing_docs)]
pub mod pb {
    include!(concat!(env!("OUT_DIR"), "/autotelic.trace.v1.rs"));
}

pub use error::TraceError;
pub use pb::{
    ClassRate, EpisodeEnd, EpisodeStart, EpochMetrics, GoalKind, Metric, NameVersion, NamedSeed,
    Phase, RunHeader, Step,
};
pub use reader::{
    read_trace, read_trace_file, DataLoss, Episode, EpisodeStream, Integrity, Trace, TraceReader,
    TraceRecord,
};
pub use schema::{
    Topic, DESCRIPTOR_SET, FORMAT_VERSION, LIBRARY, MESSAGE_ENCODING, PACKAGE, SCHEMA_ENCODING,
};
pub use writer::{is_being_written, lock_exclusive, TraceWriter, TraceWriterOptions};

// An episode's phase as the reports name it.
crate::named_enum!(Phase, "phase", {
    Unspecified => "unspecified",
    Train => "train",
    Eval => "eval",
    Demo => "demo",
    SelfEval => "self-eval",
});

impl Phase {
    /// The phase of a recorded value; an unknown value is [`Phase::Unspecified`].
    pub fn of(value: i32) -> Phase {
        Phase::try_from(value).unwrap_or(Phase::Unspecified)
    }
}
