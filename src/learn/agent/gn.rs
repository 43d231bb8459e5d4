//! Graph network: the edge MLP on every directed edge; per node, self-attention over its
//! incoming edges, summed; the node MLP on `[globals, node, aggregate]`; self-attention over
//! the nodes, summed; the readout. The twin critics share the edge MLP and both attention
//! modules; the node MLP and the readout are two copies.
//!
//! The interaction network (IN) is the same network without the globals in the edge input:
//! edges `[edge goal, pos_i, pos_j]` (8 values, in actor and critic alike), so the edge MLP's
//! output is 3 x 8 = 24 wide (the "3 x actor edge input" rule) and the action reaches the
//! critic through the node input only. Either can pool with a sum instead of attention.

use super::graph::{sum_action_grad, take_cols, Graph};
use super::heads::{mlp2, q_head};
use super::pool::{Pooling, SetPool};
use super::rn::edge_out;
use super::{
    Actor, ActorHead, ActorHeadTape, Critic, Dims, GoalObs, DIM_ACT, DIM_BODY, DIM_OBJ, HIDDEN,
};
use crate::learn::nn::{ensure_len, AttentionTape, Layout, Mlp, MlpTape};

/// The first stage, shared by actor and critic: edges to per-node aggregates.
#[derive(Clone, Debug)]
struct EdgeStage {
    graph: Graph,
    mp: Mlp,
    att: SetPool,
    /// Whether the edge input starts with the globals (GN) or not (IN).
    globals: bool,
}

#[derive(Clone, Debug, Default)]
struct EdgeTape {
    edge_in: Vec<f32>,
    mp: MlpTape<f32>,
    att: AttentionTape<f32>,
    /// Per-node aggregate, (batch * n) x h.
    agg: Vec<f32>,
    d_edges: Vec<f32>,
    d_edge_in: Vec<f32>,
}

impl EdgeStage {
    fn new(
        layout: &mut Layout,
        graph: Graph,
        with_action: bool,
        globals: bool,
        pooling: Pooling,
    ) -> EdgeStage {
        let (ein, eout) = if globals {
            (graph.edge_width(with_action), edge_out(&graph))
        } else {
            (graph.edge_local(), 3 * graph.edge_local())
        };
        let mp = mlp2(layout, "mp.", ein, HIDDEN, eout);
        let att = SetPool::new(layout, "edge_att.", eout, pooling);
        EdgeStage {
            graph,
            mp,
            att,
            globals,
        }
    }

    fn forward(&self, p: &[f32], x: &GoalObs, act: Option<&[f32]>, t: &mut EdgeTape) {
        let (b, ne, n) = (x.batch, self.graph.edges.len(), self.graph.dims.n_obj);
        ensure_len(&mut t.edge_in, b * ne * self.mp.inp());
        ensure_len(&mut t.agg, b * n * self.att.h);
        if self.globals {
            self.graph.edge_inputs(x, act, &mut t.edge_in);
        } else {
            self.graph.edge_inputs_local(x, &mut t.edge_in);
        }
        let e = self.mp.forward(p, &t.edge_in, b * ne, &mut t.mp);
        // Node i's incoming edges are consecutive rows: one set of n - 1 per (sample, node).
        self.att
            .forward(p, e, b * n, self.graph.per_node(), &mut t.att, &mut t.agg);
    }

    /// Given dL/d(agg) ((batch * n) x h); writes dL/d(action) if asked.
    fn backward(
        &self,
        p: &[f32],
        mut grad: Option<&mut [f32]>,
        b: usize,
        t: &mut EdgeTape,
        d_agg: &[f32],
        d_act: Option<&mut [f32]>,
    ) {
        let (ne, n, h, ein) = (
            self.graph.edges.len(),
            self.graph.dims.n_obj,
            self.att.h,
            self.mp.inp(),
        );
        ensure_len(&mut t.d_edges, b * ne * h);
        self.att.backward(
            p,
            grad.as_deref_mut(),
            &t.mp.acts[1],
            b * n,
            self.graph.per_node(),
            &mut t.att,
            d_agg,
            Some(&mut t.d_edges),
            false,
        );
        // Without globals the action never reaches the edges.
        let d_act = d_act.filter(|_| self.globals);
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
            // Edge input: [body, act, ...]. Accumulates onto the node input's share.
            sum_action_grad(&t.d_edge_in, ein, DIM_BODY, ne, b, da, true);
        }
    }
}

#[derive(Clone, Debug)]
pub struct GnActor {
    layout: Layout,
    edges: EdgeStage,
    phi: Mlp,
    node_att: SetPool,
    rho: ActorHead,
}

#[derive(Clone, Debug, Default)]
pub struct GnActorTape {
    edges: EdgeTape,
    node_in: Vec<f32>,
    phi: MlpTape<f32>,
    att: AttentionTape<f32>,
    pooled: Vec<f32>,
    head: ActorHeadTape,
    d_pooled: Vec<f32>,
    d_nodes: Vec<f32>,
    d_node_in: Vec<f32>,
    d_agg: Vec<f32>,
}

impl GnActor {
    /// The full graph network (GN), the PyTorch peer's.
    pub fn new(dims: Dims) -> GnActor {
        GnActor::with_options(dims, true, Pooling::Attention)
    }

    /// The interaction network (IN): no globals in the edge input.
    pub fn interaction(dims: Dims) -> GnActor {
        GnActor::with_options(dims, false, Pooling::Attention)
    }

    /// GN (`edge_globals`) or IN, pooling every set with `pooling`.
    pub fn with_options(dims: Dims, edge_globals: bool, pooling: Pooling) -> GnActor {
        let mut layout = Layout::new();
        let edges = EdgeStage::new(&mut layout, Graph::new(dims), false, edge_globals, pooling);
        let node_in = DIM_BODY + DIM_OBJ + edges.att.h; // GN 79, IN 49
        let phi = mlp2(
            &mut layout,
            "phi.",
            node_in,
            HIDDEN,
            dims.node_factor * node_in,
        );
        let node_att = SetPool::new(
            &mut layout,
            "node_att.",
            dims.node_factor * node_in,
            pooling,
        );
        let rho = ActorHead::new(
            &mut layout,
            "rho.",
            &[("l1", dims.node_factor * node_in, HIDDEN)],
        );
        GnActor {
            layout,
            edges,
            phi,
            node_att,
            rho,
        }
    }
}

impl Actor for GnActor {
    type Tape = GnActorTape;

    fn layout(&self) -> &Layout {
        &self.layout
    }

    fn dims(&self) -> Dims {
        self.edges.graph.dims
    }

    fn forward(&self, p: &[f32], x: &GoalObs, t: &mut GnActorTape) {
        let (b, n) = (x.batch, self.edges.graph.dims.n_obj);
        self.edges.forward(p, x, None, &mut t.edges);
        ensure_len(&mut t.node_in, b * n * self.phi.inp());
        ensure_len(&mut t.pooled, b * self.node_att.h);
        let g = &self.edges.graph;
        g.node_inputs(x, None, &t.edges.agg, self.edges.att.h, &mut t.node_in);
        let nodes = self.phi.forward(p, &t.node_in, b * n, &mut t.phi);
        self.node_att
            .forward(p, nodes, b, n, &mut t.att, &mut t.pooled);
        self.rho.forward(p, &t.pooled, b, &mut t.head);
    }

    fn head<'t>(&self, t: &'t GnActorTape, batch: usize) -> (&'t [f32], &'t [f32]) {
        let k = batch * DIM_ACT;
        (&t.head.mean[..k], &t.head.log_std[..k])
    }

    fn backward(
        &self,
        p: &[f32],
        grad: &mut [f32],
        b: usize,
        t: &mut GnActorTape,
        d_mean: &[f32],
        d_log_std: &[f32],
    ) {
        let n = self.edges.graph.dims.n_obj;
        let (hn, hin, ha) = (self.node_att.h, self.phi.inp(), self.edges.att.h);
        ensure_len(&mut t.d_pooled, b * hn);
        ensure_len(&mut t.d_nodes, b * n * hn);
        ensure_len(&mut t.d_node_in, b * n * hin);
        ensure_len(&mut t.d_agg, b * n * ha);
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
        self.node_att.backward(
            p,
            Some(&mut *grad),
            &t.phi.acts[1],
            b,
            n,
            &mut t.att,
            &t.d_pooled,
            Some(&mut t.d_nodes),
            false,
        );
        self.phi.backward(
            p,
            Some(&mut *grad),
            &t.node_in,
            b * n,
            &mut t.phi,
            &t.d_nodes,
            Some(&mut t.d_node_in),
            false,
        );
        // Node input [body, obj, agg]: the aggregate is the last ha columns.
        take_cols(&t.d_node_in, hin, hin - ha, ha, b * n, &mut t.d_agg);
        self.edges
            .backward(p, Some(grad), b, &mut t.edges, &t.d_agg, None);
    }
}

#[derive(Clone, Debug)]
pub struct GnCritic {
    layout: Layout,
    edges: EdgeStage,
    phi: [Mlp; 2],
    node_att: SetPool,
    rho: [Mlp; 2],
}

#[derive(Clone, Debug, Default)]
pub struct GnCriticTape {
    edges: EdgeTape,
    node_in: Vec<f32>,
    phi: [MlpTape<f32>; 2],
    att: [AttentionTape<f32>; 2],
    pooled: [Vec<f32>; 2],
    rho: [MlpTape<f32>; 2],
    d_pooled: Vec<f32>,
    d_nodes: Vec<f32>,
    d_node_in: Vec<f32>,
    d_agg: Vec<f32>,
}

impl GnCritic {
    /// The full graph network (GN), the PyTorch peer's.
    pub fn new(dims: Dims) -> GnCritic {
        GnCritic::with_options(dims, true, Pooling::Attention)
    }

    /// The interaction network (IN): no globals (no body, no action) in the edge input.
    pub fn interaction(dims: Dims) -> GnCritic {
        GnCritic::with_options(dims, false, Pooling::Attention)
    }

    /// GN (`edge_globals`) or IN, pooling every set with `pooling`.
    pub fn with_options(dims: Dims, edge_globals: bool, pooling: Pooling) -> GnCritic {
        let mut layout = Layout::new();
        let edges = EdgeStage::new(&mut layout, Graph::new(dims), true, edge_globals, pooling);
        let node_in = DIM_ACT + DIM_BODY + DIM_OBJ + edges.att.h; // GN 83, IN 53
        let phi1 = mlp2(
            &mut layout,
            "phi1.",
            node_in,
            HIDDEN,
            dims.node_factor * node_in,
        );
        let phi2 = mlp2(
            &mut layout,
            "phi2.",
            node_in,
            HIDDEN,
            dims.node_factor * node_in,
        );
        let node_att = SetPool::new(
            &mut layout,
            "node_att.",
            dims.node_factor * node_in,
            pooling,
        );
        let rho1 = q_head(&mut layout, "rho1.", dims.node_factor * node_in);
        let rho2 = q_head(&mut layout, "rho2.", dims.node_factor * node_in);
        GnCritic {
            layout,
            edges,
            phi: [phi1, phi2],
            node_att,
            rho: [rho1, rho2],
        }
    }
}

impl Critic for GnCritic {
    type Tape = GnCriticTape;

    fn layout(&self) -> &Layout {
        &self.layout
    }

    fn dims(&self) -> Dims {
        self.edges.graph.dims
    }

    fn forward(&self, p: &[f32], x: &GoalObs, act: &[f32], t: &mut GnCriticTape) {
        let (b, n) = (x.batch, self.edges.graph.dims.n_obj);
        self.edges.forward(p, x, Some(act), &mut t.edges);
        ensure_len(&mut t.node_in, b * n * self.phi[0].inp());
        let g = &self.edges.graph;
        g.node_inputs(x, Some(act), &t.edges.agg, self.edges.att.h, &mut t.node_in);
        for k in 0..2 {
            ensure_len(&mut t.pooled[k], b * self.node_att.h);
            let nodes = self.phi[k].forward(p, &t.node_in, b * n, &mut t.phi[k]);
            // The same node attention for both critics, each with its own activations.
            self.node_att
                .forward(p, nodes, b, n, &mut t.att[k], &mut t.pooled[k]);
            self.rho[k].forward(p, &t.pooled[k], b, &mut t.rho[k]);
        }
    }

    fn q<'t>(&self, t: &'t GnCriticTape, batch: usize) -> (&'t [f32], &'t [f32]) {
        (&t.rho[0].acts[1][..batch], &t.rho[1].acts[1][..batch])
    }

    fn backward(
        &self,
        p: &[f32],
        mut grad: Option<&mut [f32]>,
        b: usize,
        t: &mut GnCriticTape,
        dq1: &[f32],
        dq2: &[f32],
        d_act: Option<&mut [f32]>,
    ) {
        let n = self.edges.graph.dims.n_obj;
        let (hn, hin, ha) = (self.node_att.h, self.phi[0].inp(), self.edges.att.h);
        ensure_len(&mut t.d_pooled, b * hn);
        ensure_len(&mut t.d_nodes, b * n * hn);
        ensure_len(&mut t.d_node_in, b * n * hin);
        ensure_len(&mut t.d_agg, b * n * ha);
        for (k, dq) in [dq1, dq2].into_iter().enumerate() {
            self.rho[k].backward(
                p,
                grad.as_deref_mut(),
                &t.pooled[k],
                b,
                &mut t.rho[k],
                dq,
                Some(&mut t.d_pooled),
                false,
            );
            self.node_att.backward(
                p,
                grad.as_deref_mut(),
                &t.phi[k].acts[1],
                b,
                n,
                &mut t.att[k],
                &t.d_pooled,
                Some(&mut t.d_nodes),
                false,
            );
            // Both node MLPs read the same node input: their gradients add up.
            self.phi[k].backward(
                p,
                grad.as_deref_mut(),
                &t.node_in,
                b * n,
                &mut t.phi[k],
                &t.d_nodes,
                Some(&mut t.d_node_in),
                k == 1,
            );
        }
        // Node input [act, body, obj, agg]: the aggregate is the last ha columns, the action
        // the first 4.
        take_cols(&t.d_node_in, hin, hin - ha, ha, b * n, &mut t.d_agg);
        let mut d_act = d_act;
        if let Some(da) = d_act.as_deref_mut() {
            sum_action_grad(&t.d_node_in, hin, 0, n, b, da, false);
        }
        self.edges
            .backward(p, grad, b, &mut t.edges, &t.d_agg, d_act);
    }
}
