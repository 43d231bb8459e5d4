//! Stage 4, analysis: re-simulation of recorded episodes (`replay`), the failure taxonomy and
//! the choice of cases to show (`eval`), many runs compared (`compare`), the seeds that part
//! from the others (`diagnose`), the statistics they use (`stats`) and the replay of a
//! stream of episodes on a thread pool (`stream`). Pure functions of traces
//! and episode outcomes: nothing here writes a file.
//!
//! May use: `sim` and `trace`. Not `learn` (a trace is analysed without the learner that wrote
//! it) and not `output`.

pub mod baseline;
pub mod compare;
pub mod diagnose;
pub mod eval;
pub mod health;
pub mod replay;
pub mod stats;
pub mod stream;

#[cfg(test)]
mod replay_tests;
