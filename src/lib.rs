//! autotelic: object-centred autotelic agents in a deterministic manipulation world, with
//! bit-exact traces and a replay-and-analysis toolkit. See ARCHITECTURE.md for the map.

pub mod agent;
pub mod app;
pub mod compare;
pub mod demo;
pub mod diagnose;
pub mod document;
pub mod eval;
pub mod goals;
pub mod nn;
pub mod plots;
pub mod replay;
pub mod report;
pub mod rng;
pub mod rollout;
pub mod stats;
pub mod tables;
pub mod trace;
pub mod train;
pub mod viz;
pub mod world;

/// Prints a line to stdout, for the binaries: a closed pipe (`| head`) ends the output quietly
/// instead of panicking.
#[macro_export]
macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stdout().lock(), $($arg)*);
    }};
}
