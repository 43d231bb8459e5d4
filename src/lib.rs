//! autotelic: object-centred autotelic agents in a deterministic manipulation world, with
//! bit-exact traces and a replay-and-analysis toolkit. See ARCHITECTURE.md for the map.

pub mod agent;
pub mod app;
pub mod demo;
pub mod goals;
pub mod nn;
pub mod replay;
pub mod report;
pub mod rng;
pub mod rollout;
pub mod trace;
pub mod train;
pub mod world;
