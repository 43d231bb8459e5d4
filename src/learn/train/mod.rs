//! Training: the replay buffer, the input normalisers, multi-criteria hindsight relabelling,
//! semantic goal discovery with the transfer scenarios' held-out filter, and the
//! learning-progress curriculum. The training loop, workers and checkpoints build on these.

pub mod buffer;
pub mod checkpoint;
pub mod collective;
pub mod config;
pub mod curriculum;
pub mod discovery;
pub mod her;
pub mod learner;
#[cfg(feature = "mpi")]
pub mod mpi;
pub mod normalizer;
pub mod run;
pub mod session;

#[cfg(test)]
mod point_mass;
#[cfg(test)]
mod tests;
