//! End-to-end tests of the two binaries and the committed golden traces.
//!
//! One test binary (so the crate and its binaries are linked once): `bad_input` covers every way
//! `autotelic-report` can be handed something that is not a good trace, `replay` the verification
//! of good traces and its report files, `failure` the failure kinds of replayed episodes,
//! `golden` the committed fixtures and cross-process determinism of `autotelic demo`, `stages`
//! the rule that a stage of the library uses only the stages before it; `faults` full disks,
//! unwritable outputs, traces read while written, damaged checkpoints and kills; `bounds` the
//! allocations that hostile lengths may drive; `mpi` (with the `mpi` feature) training under
//! `mpirun`.

mod bad_input;
mod bounds;
mod compare;
mod document;
mod failure;
mod faults;
mod golden;
mod health;
mod helpers;
#[cfg(feature = "mpi")]
mod mpi;
mod regression;
mod replay;
mod rerun;
mod stages;
mod train;

/// Records each thread's largest allocation, for the bounds tests.
#[global_allocator]
static ALLOCATOR: bounds::Tracking = bounds::Tracking;
