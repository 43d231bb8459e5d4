//! How training processes agree: the collective operations the loop calls after its local
//! worker threads have combined their results. One process needs none of them
//! ([`SingleProcess`]); an MPI implementation provides the same operations over
//! `MPI_Allreduce` / `MPI_Allgatherv`, with the same fixed rank order, and nothing else in the
//! loop changes.
//!
//! Every operation is deterministic: sums are taken in rank order, gathers concatenate in rank
//! order, so one seed gives one run for a given number of processes and threads.

/// The collective operations of the training loop.
pub trait Collective: Send {
    /// This process's rank, 0..size.
    fn rank(&self) -> usize;
    /// Number of processes.
    fn size(&self) -> usize;
    /// Elementwise sum over processes, in rank order; every process gets the result.
    fn all_reduce_sum_f32(&mut self, buf: &mut [f32]);
    /// As [`Collective::all_reduce_sum_f32`], for the normalisers' f64 sums.
    fn all_reduce_sum_f64(&mut self, buf: &mut [f64]);
    /// Every process's `local`, concatenated in rank order.
    fn all_gather_f32(&mut self, local: &[f32]) -> Vec<f32>;
    /// Rank 0's `buf` everywhere (the parameters at start and after loading a checkpoint).
    fn broadcast_f32(&mut self, buf: &mut [f32]);
}

/// A single training process: every operation is the identity.
#[derive(Clone, Copy, Debug, Default)]
pub struct SingleProcess;

impl Collective for SingleProcess {
    fn rank(&self) -> usize {
        0
    }
    fn size(&self) -> usize {
        1
    }
    fn all_reduce_sum_f32(&mut self, _buf: &mut [f32]) {}
    fn all_reduce_sum_f64(&mut self, _buf: &mut [f64]) {}
    fn all_gather_f32(&mut self, local: &[f32]) -> Vec<f32> {
        local.to_vec()
    }
    fn broadcast_f32(&mut self, _buf: &mut [f32]) {}
}
