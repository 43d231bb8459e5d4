//! Relation network: the edge MLP on every directed edge, self-attention over all edges of a
//! sample, summed, then the readout. The twin Q heads read the same pooled vector. It can pool
//! with a sum instead of attention (the ablation). With matched capacity
//! ([`Dims::matched`]) a second edge MLP, `mp_stack`, is stacked after the first, shared by the
//! twin critics like the first.

use super::graph::{sum_action_grad, Graph};
use super::heads::{q_head, Stacked, StackedTape};
use super::pool::{Pooling, SetPool};
use super::{Actor, ActorHead, ActorHeadTape, Critic, Dims, GoalObs, DIM_ACT, DIM_BODY, HIDDEN};
use crate::learn::nn::{ensure_len, AttentionTape, Layout, Mlp, MlpTape};

/// The edge MLP's output width: 3x the actor's edge input (54 for every network).
pub(crate) fn edge_out(graph: &Graph) -> usize {
    3 * graph.edge_width(false)
}

#[derive(Clone, Debug)]
pub struct RnActor {
    graph: Graph,
    layout: Layout,
    /// The edge MLP, and the stacked one with matched capacity.
    mp: Stacked,
    edge_att: SetPool,
    rho: ActorHead,
}

#[derive(Clone, Debug, Default)]
pub struct RnActorTape {
    edge_in: Vec<f32>,
    mp: StackedTape,
    att: AttentionTape<f32>,
    pooled: Vec<f32>,
    head: ActorHeadTape,
    d_pooled: Vec<f32>,
    d_edges: Vec<f32>,
}

impl RnActor {
    /// The PyTorch peer's relation network.
    pub fn new(dims: Dims) -> RnActor {
        RnActor::with_pooling(dims, Pooling::Attention)
    }

    pub fn with_pooling(dims: Dims, pooling: Pooling) -> RnActor {
        let graph = Graph::new(dims);
        let mut layout = Layout::new();
        let (ein, eout) = (graph.edge_width(false), edge_out(&graph));
        let mp = Stacked::new(&mut layout, "mp.", ein, eout, dims.matched);
        let edge_att = SetPool::new(&mut layout, "edge_att.", eout, pooling);
        let rho = ActorHead::new(&mut layout, "rho.", &[("l1", eout, HIDDEN)]);
        RnActor {
            graph,
            layout,
            mp,
            edge_att,
            rho,
        }
    }
}

impl Actor for RnActor {
    type Tape = RnActorTape;

    fn layout(&self) -> &Layout {
        &self.layout
    }

    fn dims(&self) -> Dims {
        self.graph.dims
    }

    fn forward(&self, p: &[f32], x: &GoalObs, t: &mut RnActorTape) {
        let (b, ne, h) = (x.batch, self.graph.edges.len(), self.edge_att.h);
        ensure_len(&mut t.edge_in, b * ne * self.mp.inp());
        ensure_len(&mut t.pooled, b * h);
        self.graph.edge_inputs(x, None, &mut t.edge_in);
        let e = self.mp.forward(p, &t.edge_in, b * ne, &mut t.mp);
        // One set per sample: all of its edges.
        self.edge_att
            .forward(p, e, b, ne, &mut t.att, &mut t.pooled);
        self.rho.forward(p, &t.pooled, b, &mut t.head);
    }

    fn head<'t>(&self, t: &'t RnActorTape, batch: usize) -> (&'t [f32], &'t [f32]) {
        let n = batch * DIM_ACT;
        (&t.head.mean[..n], &t.head.log_std[..n])
    }

    fn backward(
        &self,
        p: &[f32],
        grad: &mut [f32],
        b: usize,
        t: &mut RnActorTape,
        d_mean: &[f32],
        d_log_std: &[f32],
    ) {
        let (ne, h) = (self.graph.edges.len(), self.edge_att.h);
        ensure_len(&mut t.d_pooled, b * h);
        ensure_len(&mut t.d_edges, b * ne * h);
        self.rho.backward(
            p,
            grad,
            &t.pooled,
            b,
            &mut t.head,
            d_mean,
            d_log_std,
            Some(&mut t.d_pooled),
        );
        let e = self.mp.output(&t.mp, b * ne);
        self.edge_att.backward(
            p,
            Some(&mut *grad),
            e,
            b,
            ne,
            &mut t.att,
            &t.d_pooled,
            Some(&mut t.d_edges),
            false,
        );
        self.mp.backward(
            p,
            Some(grad),
            &t.edge_in,
            b * ne,
            &mut t.mp,
            &t.d_edges,
            None,
            false,
        );
    }
}

#[derive(Clone, Debug)]
pub struct RnCritic {
    graph: Graph,
    layout: Layout,
    /// The edge MLP, and the stacked one with matched capacity.
    mp: Stacked,
    edge_att: SetPool,
    rho1: Mlp,
    rho2: Mlp,
}

#[derive(Clone, Debug, Default)]
pub struct RnCriticTape {
    edge_in: Vec<f32>,
    mp: StackedTape,
    att: AttentionTape<f32>,
    pooled: Vec<f32>,
    rho1: MlpTape<f32>,
    rho2: MlpTape<f32>,
    d_pooled: Vec<f32>,
    d_edges: Vec<f32>,
    d_edge_in: Vec<f32>,
}

impl RnCritic {
    /// The PyTorch peer's relation network.
    pub fn new(dims: Dims) -> RnCritic {
        RnCritic::with_pooling(dims, Pooling::Attention)
    }

    pub fn with_pooling(dims: Dims, pooling: Pooling) -> RnCritic {
        let graph = Graph::new(dims);
        let mut layout = Layout::new();
        let (ein, eout) = (graph.edge_width(true), edge_out(&graph));
        let mp = Stacked::new(&mut layout, "mp.", ein, eout, dims.matched);
        let edge_att = SetPool::new(&mut layout, "edge_att.", eout, pooling);
        let rho1 = q_head(&mut layout, "rho1.", eout);
        let rho2 = q_head(&mut layout, "rho2.", eout);
        RnCritic {
            graph,
            layout,
            mp,
            edge_att,
            rho1,
            rho2,
        }
    }
}

impl Critic for RnCritic {
    type Tape = RnCriticTape;

    fn layout(&self) -> &Layout {
        &self.layout
    }

    fn dims(&self) -> Dims {
        self.graph.dims
    }

    fn forward(&self, p: &[f32], x: &GoalObs, act: &[f32], t: &mut RnCriticTape) {
        let (b, ne, h) = (x.batch, self.graph.edges.len(), self.edge_att.h);
        ensure_len(&mut t.edge_in, b * ne * self.mp.inp());
        ensure_len(&mut t.pooled, b * h);
        self.graph.edge_inputs(x, Some(act), &mut t.edge_in);
        let e = self.mp.forward(p, &t.edge_in, b * ne, &mut t.mp);
        self.edge_att
            .forward(p, e, b, ne, &mut t.att, &mut t.pooled);
        self.rho1.forward(p, &t.pooled, b, &mut t.rho1);
        self.rho2.forward(p, &t.pooled, b, &mut t.rho2);
    }

    fn q<'t>(&self, t: &'t RnCriticTape, batch: usize) -> (&'t [f32], &'t [f32]) {
        (&t.rho1.acts[1][..batch], &t.rho2.acts[1][..batch])
    }

    fn backward(
        &self,
        p: &[f32],
        mut grad: Option<&mut [f32]>,
        b: usize,
        t: &mut RnCriticTape,
        dq1: &[f32],
        dq2: &[f32],
        d_act: Option<&mut [f32]>,
    ) {
        let (ne, h, ein) = (self.graph.edges.len(), self.edge_att.h, self.mp.inp());
        ensure_len(&mut t.d_pooled, b * h);
        ensure_len(&mut t.d_edges, b * ne * h);
        // Both heads read the pooled vector: their gradients add up.
        self.rho1.backward(
            p,
            grad.as_deref_mut(),
            &t.pooled,
            b,
            &mut t.rho1,
            dq1,
            Some(&mut t.d_pooled),
            false,
        );
        self.rho2.backward(
            p,
            grad.as_deref_mut(),
            &t.pooled,
            b,
            &mut t.rho2,
            dq2,
            Some(&mut t.d_pooled),
            true,
        );
        self.edge_att.backward(
            p,
            grad.as_deref_mut(),
            self.mp.output(&t.mp, b * ne),
            b,
            ne,
            &mut t.att,
            &t.d_pooled,
            Some(&mut t.d_edges),
            false,
        );
        let want_dx = d_act.is_some();
        if want_dx {
            ensure_len(&mut t.d_edge_in, b * ne * ein);
        }
        self.mp.backward(
            p,
            grad,
            &t.edge_in,
            b * ne,
            &mut t.mp,
            &t.d_edges,
            super::maybe(&mut t.d_edge_in, want_dx),
            false,
        );
        if let Some(da) = d_act {
            // The action sits right after the body in every edge input.
            sum_action_grad(&t.d_edge_in, ein, DIM_BODY, ne, b, da, false);
        }
    }
}
