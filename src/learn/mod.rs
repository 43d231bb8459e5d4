//! Stage 3, learning: the hand-written network layer on `gemm` (`nn`), the actors, critics and
//! the SAC update (`agent`), and training (`train`: configs, buffers, MC-HER, the curriculum,
//! workers, checkpoints and a run in a directory).
//!
//! May use: `sim` and `trace` (training records its episodes through `trace::rollout`). Never
//! `analysis` or `output` (only tests replay training's traces with `analysis::replay`).

pub mod agent;
pub mod nn;
pub mod train;
