//! The fixed parts of the format: topics, schema names, encodings and the embedded descriptor.

/// Version of the trace format this crate writes and reads (`RunHeader.format_version`).
pub const FORMAT_VERSION: u32 = 1;

/// Protobuf package of the trace messages.
pub const PACKAGE: &str = "autotelic.trace.v1";

/// MCAP message encoding of every autotelic channel.
pub const MESSAGE_ENCODING: &str = "protobuf";

/// MCAP schema encoding of every autotelic schema.
pub const SCHEMA_ENCODING: &str = "protobuf";

/// The `library` string of the MCAP header record. Fixed for a given crate version, so that two
/// runs with the same seed produce byte-identical files.
pub const LIBRARY: &str = concat!("autotelic/", env!("CARGO_PKG_VERSION"));

/// The binary `FileDescriptorSet` compiled from `schemas/autotelic.proto` by the build script
/// (without source info). Every autotelic schema record carries it as its data, so generic MCAP
/// tools can decode the messages.
pub static DESCRIPTOR_SET: &[u8] =
    include_bytes!(concat!(env!("OUT_DIR"), "/autotelic_trace_descriptor.bin"));

/// One of the five channels of a trace.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Topic {
    /// `/run/header`: one [`RunHeader`](super::pb::RunHeader), the first message of the file.
    RunHeader,
    /// `/episode/start`: an [`EpisodeStart`](super::pb::EpisodeStart).
    EpisodeStart,
    /// `/episode/step`: a [`Step`](super::pb::Step).
    Step,
    /// `/episode/end`: an [`EpisodeEnd`](super::pb::EpisodeEnd).
    EpisodeEnd,
    /// `/epoch/metrics`: an [`EpochMetrics`](super::pb::EpochMetrics).
    EpochMetrics,
}

impl Topic {
    /// All topics, in the order their channels are declared in a trace file.
    pub const ALL: [Topic; 5] = [
        Topic::RunHeader,
        Topic::EpisodeStart,
        Topic::Step,
        Topic::EpisodeEnd,
        Topic::EpochMetrics,
    ];

    /// The MCAP topic name, for example `/episode/step`.
    pub const fn name(self) -> &'static str {
        match self {
            Topic::RunHeader => "/run/header",
            Topic::EpisodeStart => "/episode/start",
            Topic::Step => "/episode/step",
            Topic::EpisodeEnd => "/episode/end",
            Topic::EpochMetrics => "/epoch/metrics",
        }
    }

    /// The MCAP schema name: the fully qualified protobuf message name, for example
    /// `autotelic.trace.v1.Step`.
    pub const fn schema_name(self) -> &'static str {
        match self {
            Topic::RunHeader => "autotelic.trace.v1.RunHeader",
            Topic::EpisodeStart => "autotelic.trace.v1.EpisodeStart",
            Topic::Step => "autotelic.trace.v1.Step",
            Topic::EpisodeEnd => "autotelic.trace.v1.EpisodeEnd",
            Topic::EpochMetrics => "autotelic.trace.v1.EpochMetrics",
        }
    }

    /// The topic with this MCAP topic name, if it is one of the five.
    pub fn from_name(name: &str) -> Option<Topic> {
        Topic::ALL.into_iter().find(|t| t.name() == name)
    }

    /// Position in [`Topic::ALL`].
    pub(crate) const fn index(self) -> usize {
        self as usize
    }
}
