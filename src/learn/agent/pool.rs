//! Set pooling of the graph networks: one-head self-attention summed over the set (the
//! paper's), or a plain sum (the ablation, docs/learning.md#pooling-ablation); and the set stage every
//! graph network is built on, [`PooledSet`]: the stacked MLP on every element of a set, then
//! the pooling.
//!
//! A batch of sets is `sets * len` rows, set s in rows `s * len .. (s + 1) * len`: for RN all
//! edges of a sample, for GN's and IN's edge stage the incoming edges of one node, for the node
//! stages all nodes of a sample. Pooled, it is `sets` rows.

use super::heads::{Stacked, StackedTape};
use super::Dims;
use crate::learn::nn::{ensure_len, sum_pool, AttentionPool, AttentionTape, Layout};

/// How a graph network pools a set (a node's incoming edges, or all nodes or edges).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum Pooling {
    /// Self-attention over the set, then summed (the paper's).
    #[default]
    Attention,
    /// The sum over the set, no parameters (the ablation).
    Sum,
}

crate::named_enum!(Pooling, "pooling", {
    Attention => "attention",
    Sum => "sum",
}, any_case);

/// `{prefix}q`, `k`, `v`, `dense`: one-head self-attention of width `h`, summed over the set.
/// The peer does not apply its Xavier init to these: they keep PyTorch's default.
pub fn attention(layout: &mut Layout, prefix: &str, h: usize) -> AttentionPool {
    AttentionPool {
        q: layout.linear(&format!("{prefix}q"), h, h, true),
        k: layout.linear(&format!("{prefix}k"), h, h, true),
        v: layout.linear(&format!("{prefix}v"), h, h, true),
        out: layout.linear(&format!("{prefix}dense"), h, h, true),
        h,
    }
}

/// Pools `sets` sets of `len` rows of width `h` into `sets` rows of width `h`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct SetPool {
    /// The attention module; `None` for sum pooling.
    att: Option<AttentionPool>,
    pub h: usize,
}

impl SetPool {
    /// Registers `{prefix}q`, `k`, `v`, `dense` for attention; nothing for a sum.
    pub fn new(layout: &mut Layout, prefix: &str, h: usize, pooling: Pooling) -> SetPool {
        let att = match pooling {
            Pooling::Attention => Some(attention(layout, prefix, h)),
            Pooling::Sum => None,
        };
        SetPool { att, h }
    }

    /// `x`: (sets * len) x h, set s in rows `s * len .. (s + 1) * len`; writes `y` (sets x h).
    pub fn forward(
        &self,
        p: &[f32],
        x: &[f32],
        sets: usize,
        len: usize,
        tape: &mut AttentionTape<f32>,
        y: &mut [f32],
    ) {
        match &self.att {
            Some(att) => att.forward(p, x, sets, len, tape, y),
            None => sum_pool(x, sets, len, self.h, y),
        }
    }

    /// Backward given `dy` (sets x h): adds parameter gradients to `grad` (attention only) and
    /// writes, or with `accumulate_dx` adds, `dx` ((sets * len) x h).
    #[allow(clippy::too_many_arguments)]
    pub fn backward(
        &self,
        p: &[f32],
        grad: Option<&mut [f32]>,
        x: &[f32],
        sets: usize,
        len: usize,
        tape: &mut AttentionTape<f32>,
        dy: &[f32],
        dx: Option<&mut [f32]>,
        accumulate_dx: bool,
    ) {
        match &self.att {
            Some(att) => att.backward(p, grad, x, sets, len, tape, dy, dx, accumulate_dx),
            None => {
                let Some(dx) = dx else { return };
                let h = self.h;
                // Every element of a set receives the set's gradient.
                for s in 0..sets {
                    let d = &dy[s * h..(s + 1) * h];
                    for l in 0..len {
                        let r = s * len + l;
                        let row = &mut dx[r * h..(r + 1) * h];
                        if accumulate_dx {
                            for (o, &v) in row.iter_mut().zip(d) {
                                *o += v;
                            }
                        } else {
                            row.copy_from_slice(d);
                        }
                    }
                }
            }
        }
    }
}

/// The module names and widths of a set stage, what an architecture states of it.
#[derive(Clone, Copy, Debug)]
pub struct SetSpec {
    /// The MLP's module name: `mp` on edges, `phi` on nodes.
    pub mlp: &'static str,
    /// The MLP's output width, the width of the pooled rows.
    pub out: usize,
    /// Whether a second MLP `{mlp}_stack` follows the first ([`super::Dims::stacked_mlp`],
    /// [`Stacked`]).
    pub stacked: bool,
    /// The pooling's module name: `edge_att` or `node_att`.
    pub pool: &'static str,
    pub pooling: Pooling,
    /// In a critic: one copy of the MLP for each Q head, `{mlp}1` and `{mlp}2`, the pooling
    /// shared (DS, GN, IN); or one MLP `{mlp}` that both heads read through one pooling (RN).
    pub twin: bool,
}

impl SetSpec {
    /// An edge stage: the edge MLP `mp` to `out`, pooled by `edge_att`; one for both Q heads
    /// (RN's set, and GN's and IN's edge stage).
    pub fn edges(out: usize, stacked: bool, pooling: Pooling) -> SetSpec {
        SetSpec {
            mlp: "mp",
            out,
            stacked,
            pool: "edge_att",
            pooling,
            twin: false,
        }
    }

    /// A node stage: the node MLP `phi` from rows of width `inp` to `node_factor` times that,
    /// pooled by `node_att`; a copy for each Q head (DS, GN, IN).
    pub fn nodes(dims: Dims, inp: usize, stacked: bool, pooling: Pooling) -> SetSpec {
        SetSpec {
            mlp: "phi",
            out: dims.node_factor * inp,
            stacked,
            pool: "node_att",
            pooling,
            twin: true,
        }
    }
}

/// A set stage: the stacked MLP on every element (row), then the pooling of each set. In:
/// (sets * len) x in; out: sets x h.
#[derive(Clone, Debug)]
pub struct PooledSet {
    mlp: Stacked,
    pool: SetPool,
}

/// Activations of one [`PooledSet`] application, and the gradient of its output, which the
/// stage reading it writes before [`PooledSet::backward`].
#[derive(Clone, Debug, Default)]
pub struct PooledSetTape {
    /// Sets, and rows per set, of the last forward pass.
    sets: usize,
    len: usize,
    mlp: StackedTape,
    att: AttentionTape<f32>,
    /// The pooled rows, sets x h.
    pooled: Vec<f32>,
    /// dL/d(pooled), sets x h.
    d_pooled: Vec<f32>,
    /// dL/d(MLP output), (sets * len) x h.
    d_elems: Vec<f32>,
}

impl PooledSetTape {
    /// The pooled rows of the last forward pass (sets x h).
    pub fn pooled(&self) -> &[f32] {
        &self.pooled
    }
}

impl PooledSet {
    /// The MLP `{name}.` (and `{name}_stack.`) from `inp` to `spec.out`.
    fn mlp(layout: &mut Layout, spec: &SetSpec, name: &str, inp: usize) -> Stacked {
        Stacked::new(layout, &format!("{name}."), inp, spec.out, spec.stacked)
    }

    /// The pooling `{spec.pool}.` of the MLP's output.
    fn pool(layout: &mut Layout, spec: &SetSpec) -> SetPool {
        SetPool::new(layout, &format!("{}.", spec.pool), spec.out, spec.pooling)
    }

    /// The stage `spec` describes on rows of width `inp`: registers the MLP `{mlp}.`, then the
    /// pooling `{pool}.`.
    pub fn new(layout: &mut Layout, spec: &SetSpec, inp: usize) -> PooledSet {
        let mlp = PooledSet::mlp(layout, spec, spec.mlp, inp);
        let pool = PooledSet::pool(layout, spec);
        PooledSet { mlp, pool }
    }

    /// Twin critics' copies of the stage: registers the MLPs `{mlp}1.` and `{mlp}2.`, then the
    /// one pooling both apply (the same parameters, each copy with its own activations).
    pub fn twin(layout: &mut Layout, spec: &SetSpec, inp: usize) -> [PooledSet; 2] {
        let first = PooledSet::mlp(layout, spec, &format!("{}1", spec.mlp), inp);
        let second = PooledSet::mlp(layout, spec, &format!("{}2", spec.mlp), inp);
        let pool = PooledSet::pool(layout, spec);
        [first, second].map(|mlp| PooledSet { mlp, pool })
    }

    /// Width of the pooled rows.
    pub fn out(&self) -> usize {
        self.pool.h
    }

    /// Forward over `sets` sets of `len` rows of `x`; returns the pooled rows (sets x h), kept
    /// in the tape.
    pub fn forward<'t>(
        &self,
        p: &[f32],
        x: &[f32],
        sets: usize,
        len: usize,
        tape: &'t mut PooledSetTape,
    ) -> &'t [f32] {
        let h = self.pool.h;
        (tape.sets, tape.len) = (sets, len);
        ensure_len(&mut tape.pooled, sets * h);
        let elems = self.mlp.forward(p, x, sets * len, &mut tape.mlp);
        self.pool
            .forward(p, elems, sets, len, &mut tape.att, &mut tape.pooled);
        &tape.pooled[..sets * h]
    }

    /// The pooled rows of the last forward pass, and the buffer for their gradient (sets x h
    /// each), which the backward pass of the stage reading them writes.
    pub fn pooled_and_grad<'t>(&self, tape: &'t mut PooledSetTape) -> (&'t [f32], &'t mut [f32]) {
        ensure_len(&mut tape.d_pooled, tape.sets * self.pool.h);
        (&tape.pooled, &mut tape.d_pooled)
    }

    /// Backward of the last forward pass given dL/d(pooled) (written through
    /// [`PooledSet::pooled_and_grad`]) and its `x`: adds the parameter gradients to `grad`
    /// (when given) and writes, or with `accumulate_dx` adds, `dx` ((sets * len) x in, when
    /// given).
    pub fn backward(
        &self,
        p: &[f32],
        mut grad: Option<&mut [f32]>,
        x: &[f32],
        tape: &mut PooledSetTape,
        dx: Option<&mut [f32]>,
        accumulate_dx: bool,
    ) {
        let (sets, len) = (tape.sets, tape.len);
        let rows = sets * len;
        ensure_len(&mut tape.d_elems, rows * self.pool.h);
        self.pool.backward(
            p,
            grad.as_deref_mut(),
            self.mlp.output(&tape.mlp, rows),
            sets,
            len,
            &mut tape.att,
            &tape.d_pooled,
            Some(&mut tape.d_elems),
            false,
        );
        self.mlp.backward(
            p,
            grad,
            x,
            rows,
            &mut tape.mlp,
            &tape.d_elems,
            dx,
            accumulate_dx,
        );
    }
}
