//! Stage 1, the simulation: the random streams, the world, the goal logic and the scripted
//! builder. Pure functions of a configuration, a seed and actions; nothing here knows of traces,
//! learning or reports, and nothing reads a clock, the environment or an unseeded RNG.
//!
//! May use: nothing else in the crate.

pub mod demo;
pub mod goals;
pub mod rng;
pub mod world;
