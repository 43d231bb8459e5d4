//! Training: the replay buffer, the input normalisers and multi-criteria hindsight relabelling.
//! The training loop, workers, curriculum and checkpoints build on these.

pub mod buffer;
pub mod her;
pub mod normalizer;

#[cfg(test)]
mod tests;
