//! A small, purpose-built neural-network layer for the SAC learner: no framework, no autograd.
//!
//! - Matrices are row-major `[T]` slices, one row per sample (batch x features); a layer never
//!   allocates in its forward or backward pass: every intermediate lives in a *tape* that is
//!   allocated once and reused from update to update.
//! - All parameters of a network live in one flat vector described by a [`Layout`] (PyTorch
//!   `state_dict` names and shapes, `weight` as out x in), so loading PyTorch weights, counting
//!   parameters, Adam and the Polyak average are loops over one slice. Gradients use the same
//!   layout and are *accumulated*: a parameter used twice (a critic applied to two action sets,
//!   an attention module shared by twin critics) sums its contributions.
//! - Matrix products go through the `gemm` crate on one thread ([`matmul`]); the rest are plain
//!   loops. Every piece is generic over [`Real`] (`f32` in training, `f64` in the
//!   finite-difference tests).
//!
//! The graph networks' gathers and concatenations of feature blocks (edge and node inputs, and
//! their backward: column slices and sums over broadcast copies) live with the graph, in
//! `crate::learn::agent::graph`.
//!
//! Backward passes are written by hand, next to their forward passes; `tests.rs` checks each
//! against central finite differences, and the agent's tests check whole SAC updates against
//! PyTorch.

mod adam;
mod attention;
mod linear;
mod matmul;
mod params;
mod policy;
mod real;

pub use adam::{polyak, Adam, AdamConfig, AdamStep};
pub use attention::{sum_pool, sum_pool_backward, AttentionPool, AttentionTape};
pub use linear::{relu_backward, relu_inplace, Linear, Mlp, MlpTape};
pub use matmul::{matmul, matmul_kernel, product_flops, square_product_flops_per_sec, Trans};
pub use params::{Init, Layout, ParamInfo};
pub use policy::{
    mse, mse_backward, tanh_gaussian_backward, tanh_gaussian_sample, SampleTape, LOG_STD_MAX,
    LOG_STD_MIN, TANH_EPS,
};
pub use real::Real;

/// Grow `buf` to at least `len` elements (zero-filled); never shrinks, so a tape reused with
/// the same batch size never allocates again.
pub fn ensure_len<T: Real>(buf: &mut Vec<T>, len: usize) {
    if buf.len() < len {
        buf.resize(len, T::ZERO);
    }
}

#[cfg(test)]
mod tests;
