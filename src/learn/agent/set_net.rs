//! The graph networks past their inputs (RN, DS, GN, IN). Each architecture gathers, for every
//! sample, one set of `len` rows ([`SetInputs`]: the edges for RN, the nodes for DS, GN and
//! IN, whose node rows hold the output of an edge stage, their own or, for IN's shared actor,
//! the critic's); a stacked MLP runs on every row and the rows of a sample are pooled
//! ([`PooledSet`]); then
//!
//! - the actor ([`SetActor`]): the actor head `rho` on the pooled vector;
//! - the critic ([`SetCritic`]): twin Q heads `rho1`, `rho2`, which read one pooled vector
//!   (RN), or one each from two copies of the MLP that share the pooling (DS, GN, IN).
//!
//! For a batch of b samples: rows (b * len) x width, row `s * len + l` element l of sample s;
//! MLP output (b * len) x h; pooled b x h; actor head b x 4 (mean, raw log-std); Q b each. An
//! architecture states its inputs and wiring in [`SetArch`].

use super::graph::sum_action_grad;
use super::heads::{q_head, ActorHead, ActorHeadTape};
use super::pool::{PooledSet, PooledSetTape, SetSpec};
use super::{maybe, Actor, Critic, Dims, GoalObs, Pooling, HIDDEN};
use crate::learn::nn::{ensure_len, Layout, Mlp, MlpTape};
use std::fmt::Debug;
use std::ops::Range;

/// The set of a graph network: `len` rows of `width` values per sample, gathered from the
/// observation, the goal (and a critic's action), for GN and IN through an edge stage.
pub trait SetInputs: Clone + Debug {
    /// Activations of the stage before the set (GN's and IN's edge stage; `()` for a gather).
    type Tape: Clone + Debug + Default;

    /// The sizes the network is built from.
    fn dims(&self) -> Dims;

    /// Rows per sample, `len`.
    fn per_sample(&self) -> usize;

    /// Values per row.
    fn width(&self) -> usize;

    /// Writes the rows of `x` (and `act`, a critic's) to `rows`, (batch * len) x width.
    fn forward(
        &self,
        p: &[f32],
        x: &GoalObs,
        act: Option<&[f32]>,
        tape: &mut Self::Tape,
        rows: &mut [f32],
    );

    /// The column where a critic's action starts in every row; `None` where the rows do not
    /// hold it (an actor's, IN's edges).
    fn action_col(&self) -> Option<usize>;

    /// The critic's parameters the stage reads instead of its own network's, and sends no
    /// gradient to (IN's shared actor: the critic's edge stage); empty for the others, whose
    /// [`SetInputs::forward`] reads the network's own parameters.
    fn critic_params(&self) -> Range<usize> {
        0..0
    }

    /// Whether [`SetInputs::backward`] reads dL/d(rows), with or without `d_act` asked for:
    /// a plain gather only for the action.
    fn wants_d_rows(&self, d_act: bool) -> bool {
        d_act && self.action_col().is_some()
    }

    /// Backward given dL/d(rows): adds the parameter gradients to `grad` (when given) and
    /// writes dL/d(action) (batch x 4) to `d_act` (when given). A plain gather has no
    /// parameters: only the action's gradient.
    fn backward(
        &self,
        _p: &[f32],
        _grad: Option<&mut [f32]>,
        batch: usize,
        _tape: &mut Self::Tape,
        d_rows: &[f32],
        d_act: Option<&mut [f32]>,
    ) {
        if let Some(da) = d_act {
            self.action_grad(d_rows, batch, da, false);
        }
    }

    /// `d_act` (batch x 4) = (or with `accumulate` +=) the sum over each sample's rows of their
    /// action columns in `d_rows`: the backward of copying the action into every row.
    fn action_grad(&self, d_rows: &[f32], batch: usize, d_act: &mut [f32], accumulate: bool) {
        if let Some(col) = self.action_col() {
            let (w, per) = (self.width(), self.per_sample());
            sum_action_grad(d_rows, w, col, per, batch, d_act, accumulate);
        }
    }

    /// Gathers the rows of `x` into `t` ([`SetInputs::forward`] into a buffer of the size).
    fn gather(&self, p: &[f32], x: &GoalObs, act: Option<&[f32]>, t: &mut RowsTape<Self::Tape>) {
        ensure_len(&mut t.rows, x.batch * self.per_sample() * self.width());
        self.forward(p, x, act, &mut t.inputs, &mut t.rows);
    }

    /// Sizes `t.d_rows` when the backward pass reads it; returns whether it does.
    fn size_d_rows(&self, t: &mut RowsTape<Self::Tape>, batch: usize, d_act: bool) -> bool {
        let want = self.wants_d_rows(d_act);
        if want {
            ensure_len(&mut t.d_rows, batch * self.per_sample() * self.width());
        }
        want
    }
}

/// The rows of a set and their gradient, with the tape of the stage that gathers them.
#[derive(Clone, Debug, Default)]
pub struct RowsTape<T> {
    pub inputs: T,
    /// (batch * len) x width.
    pub rows: Vec<f32>,
    /// dL/d(rows), when the inputs read it.
    pub d_rows: Vec<f32>,
}

/// What an architecture states: its inputs and the names and widths of its set stage.
pub trait SetArch: SetInputs + Sized {
    /// The actor's inputs, or the critic's (`critic`), the layout holding what parameters they
    /// have, and the set stage.
    fn build(dims: Dims, pooling: Pooling, critic: bool) -> (Self, Layout, SetSpec);
}

/// An actor: the set of `I`, the stacked MLP on every row, pooled per sample, then the actor
/// head `rho` (`rho.l1`, `rho.mean`, `rho.log_std`).
#[derive(Clone, Debug)]
pub struct SetActor<I> {
    inputs: I,
    layout: Layout,
    set: PooledSet,
    rho: ActorHead,
}

#[derive(Clone, Debug, Default)]
pub struct SetActorTape<T> {
    rows: RowsTape<T>,
    set: PooledSetTape,
    head: ActorHeadTape,
}

impl<I: SetArch> SetActor<I> {
    /// The architecture's actor (for GN the full graph network), pooling with attention.
    pub fn new(dims: Dims) -> SetActor<I> {
        Self::with_pooling(dims, Pooling::Attention)
    }

    /// The architecture's actor, pooling every set with `pooling`.
    pub fn with_pooling(dims: Dims, pooling: Pooling) -> SetActor<I> {
        SetActor::assemble(I::build(dims, pooling, false))
    }
}

impl<I: SetInputs> SetActor<I> {
    /// The actor on `inputs`: registers, after what the inputs registered in the layout, the
    /// set stage of `spec` and the head.
    pub(super) fn assemble((inputs, mut layout, spec): (I, Layout, SetSpec)) -> SetActor<I> {
        let set = PooledSet::new(&mut layout, &spec, inputs.width());
        let rho = ActorHead::new(&mut layout, "rho.", &[("l1", spec.out, HIDDEN)]);
        SetActor {
            inputs,
            layout,
            set,
            rho,
        }
    }
}

impl<I: SetInputs> Actor for SetActor<I> {
    type Tape = SetActorTape<I::Tape>;

    fn forward(&self, p: &[f32], critic: &[f32], x: &GoalObs, t: &mut Self::Tape) {
        let b = x.batch;
        // The rows from the actor's parameters, or from the critic's edge stage (IN shared).
        let stage = if self.inputs.critic_params().is_empty() {
            p
        } else {
            critic
        };
        self.inputs.gather(stage, x, None, &mut t.rows);
        // One set per sample.
        let pooled = self
            .set
            .forward(p, &t.rows.rows, b, self.inputs.per_sample(), &mut t.set);
        self.rho.forward(p, pooled, b, &mut t.head);
    }

    fn head<'t>(&self, t: &'t Self::Tape, batch: usize) -> (&'t [f32], &'t [f32]) {
        t.head.outputs(batch)
    }

    fn backward(
        &self,
        p: &[f32],
        grad: &mut [f32],
        b: usize,
        t: &mut Self::Tape,
        d_mean: &[f32],
        d_log_std: &[f32],
    ) {
        let want_dx = self.inputs.size_d_rows(&mut t.rows, b, false);
        let (pooled, d_pooled) = self.set.pooled_and_grad(&mut t.set);
        self.rho.backward(
            p,
            grad,
            pooled,
            b,
            &mut t.head,
            d_mean,
            d_log_std,
            Some(d_pooled),
        );
        let d_rows = maybe(&mut t.rows.d_rows, want_dx);
        self.set
            .backward(p, Some(&mut *grad), &t.rows.rows, &mut t.set, d_rows, false);
        let rows = &mut t.rows;
        self.inputs
            .backward(p, Some(grad), b, &mut rows.inputs, &rows.d_rows, None);
    }

    fn shared_critic_params(&self) -> Range<usize> {
        self.inputs.critic_params()
    }

    fn layout(&self) -> &Layout {
        &self.layout
    }

    fn dims(&self) -> Dims {
        self.inputs.dims()
    }
}

/// Twin Q networks: the set of `I`, the stacked MLP on every row, pooled per sample, then the Q
/// heads `rho1` and `rho2` (Linear-ReLU-Linear(1)), reading one pooled vector or one each
/// ([`SetSpec::twin`]).
#[derive(Clone, Debug)]
pub struct SetCritic<I> {
    inputs: I,
    layout: Layout,
    /// One set stage read by both heads, or one for each.
    sets: Vec<PooledSet>,
    rho: [Mlp; 2],
}

#[derive(Clone, Debug, Default)]
pub struct SetCriticTape<T> {
    rows: RowsTape<T>,
    sets: [PooledSetTape; 2],
    rho: [MlpTape<f32>; 2],
}

impl<I: SetInputs> SetCritic<I> {
    /// The critic on `inputs`: registers, after what the inputs registered in the layout, the
    /// set stage of `spec` (once, or the twin copies) and the two Q heads.
    pub(super) fn assemble((inputs, mut layout, spec): (I, Layout, SetSpec)) -> SetCritic<I> {
        let inp = inputs.width();
        let sets = if spec.twin {
            PooledSet::twin(&mut layout, &spec, inp).to_vec()
        } else {
            vec![PooledSet::new(&mut layout, &spec, inp)]
        };
        let rho = ["rho1.", "rho2."].map(|name| q_head(&mut layout, name, spec.out));
        SetCritic {
            inputs,
            layout,
            sets,
            rho,
        }
    }

    /// The set stage Q head `k` reads.
    fn set_of(&self, k: usize) -> usize {
        k.min(self.sets.len() - 1)
    }
}

impl<I: SetArch> SetCritic<I> {
    /// The architecture's twin critic (for GN the full graph network), pooling with attention.
    pub fn new(dims: Dims) -> SetCritic<I> {
        SetCritic::with_pooling(dims, Pooling::Attention)
    }

    /// The architecture's twin critic, pooling every set with `pooling`.
    pub fn with_pooling(dims: Dims, pooling: Pooling) -> SetCritic<I> {
        SetCritic::assemble(I::build(dims, pooling, true))
    }
}

impl<I: SetInputs> Critic for SetCritic<I> {
    type Tape = SetCriticTape<I::Tape>;

    fn forward(&self, p: &[f32], x: &GoalObs, act: &[f32], t: &mut Self::Tape) {
        let (b, len) = (x.batch, self.inputs.per_sample());
        self.inputs.gather(p, x, Some(act), &mut t.rows);
        for (set, tape) in self.sets.iter().zip(&mut t.sets) {
            // The copies share the pooling, each with its own activations.
            set.forward(p, &t.rows.rows, b, len, tape);
        }
        for k in 0..2 {
            let pooled = t.sets[self.set_of(k)].pooled();
            self.rho[k].forward(p, pooled, b, &mut t.rho[k]);
        }
    }

    fn q<'t>(&self, t: &'t Self::Tape, batch: usize) -> (&'t [f32], &'t [f32]) {
        (&t.rho[0].acts[1][..batch], &t.rho[1].acts[1][..batch])
    }

    fn backward(
        &self,
        p: &[f32],
        mut grad: Option<&mut [f32]>,
        b: usize,
        t: &mut Self::Tape,
        dq1: &[f32],
        dq2: &[f32],
        d_act: Option<&mut [f32]>,
    ) {
        let want_dx = self.inputs.size_d_rows(&mut t.rows, b, d_act.is_some());
        let shared = self.sets.len() == 1;
        for (k, dq) in [dq1, dq2].into_iter().enumerate() {
            let i = self.set_of(k);
            // Both heads on one set: the second head's gradient adds to the first's.
            let (pooled, d_pooled) = self.sets[i].pooled_and_grad(&mut t.sets[i]);
            self.rho[k].backward(
                p,
                grad.as_deref_mut(),
                pooled,
                b,
                &mut t.rho[k],
                dq,
                Some(d_pooled),
                shared && k == 1,
            );
            // A set's backward once its last head is done. The twin copies read the same
            // rows: their input gradients add up.
            if !shared || k == 1 {
                let d_rows = maybe(&mut t.rows.d_rows, want_dx);
                let g = grad.as_deref_mut();
                self.sets[i].backward(p, g, &t.rows.rows, &mut t.sets[i], d_rows, i == 1);
            }
        }
        let rows = &mut t.rows;
        self.inputs
            .backward(p, grad, b, &mut rows.inputs, &rows.d_rows, d_act);
    }

    fn layout(&self) -> &Layout {
        &self.layout
    }

    fn dims(&self) -> Dims {
        self.inputs.dims()
    }
}
