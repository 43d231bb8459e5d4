//! autotelic: object-centred autotelic agents in a deterministic manipulation world, with
//! bit-exact traces and a replay-and-analysis toolkit. See ARCHITECTURE.md for the map.

// The stages of the data flow, each using only the stages above it (ARCHITECTURE.md):
pub mod sim; // 1. the world, goals, the scripted builder, random streams
pub mod trace; // 2. the trace format and recording an episode (rollout)
pub mod learn; // 3. networks, SAC, training
pub mod analysis; // 4. replay, failure taxonomy, comparison, diagnosis, statistics
pub mod output; // 5. summary, tables, charts, documents, rerun scenes
pub mod app; // 6. the commands as library functions, and their exit codes

/// Prints a line to stdout, for the binaries: a closed pipe (`| head`) ends the output quietly
/// instead of panicking.
#[macro_export]
macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stdout().lock(), $($arg)*);
    }};
}
