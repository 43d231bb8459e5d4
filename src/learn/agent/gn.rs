//! Graph network: the edge MLP on every directed edge; per node, self-attention over its
//! incoming edges, summed; the node MLP on `[globals, node, aggregate]`; self-attention over
//! the nodes, summed; the readout. The twin critics share the edge MLP and both attention
//! modules; the node MLP and the readout are two copies.
//!
//! The interaction network (IN) is the same network without the globals in the edge input:
//! edges `[edge goal, pos_i, pos_j]` (8 values, in actor and critic alike), so the edge MLP's
//! output is 3 x 8 = 24 wide (the "3 x actor edge input" rule) and the action reaches the
//! critic through the node input only. Either can pool with a sum instead of attention. The
//! IN actor here has an edge stage of its own ([`InWiring::Separate`]); the shared wiring's
//! actor borrows the critic's (`in_shared.rs`), and its critic is this one on
//! [`Graph::interaction`]'s edges.
//!
//! The set of a sample is its node rows ([`GnNodes`]): actor `[body, obj_i, agg_i]`, critic
//! `[act, body, obj_i, agg_i]` (GN 79 and 83 values for 5 blocks, IN 49 and 53), where
//! `agg_i`, (batch * n) x 54 (IN 24), is the edge stage's: the edge rows ([`EdgeInputs`]) through
//! the edge MLP `mp`, pooled by `edge_att` over each node's incoming edges.

use super::graph::{take_cols, EdgeInputs, Graph};
use super::pool::{PooledSet, PooledSetTape, Pooling, SetSpec};
use super::rn::edge_out;
use super::set_net::{RowsTape, SetActor, SetArch, SetCritic, SetInputs};
use super::{maybe, Dims, GoalObs, InWiring, DIM_ACT, DIM_BODY, DIM_OBJ};
use crate::learn::nn::Layout;

/// The graph network's actor (`GnActor::new`: GN, the PyTorch peer's; `interaction`: IN).
pub type GnActor = SetActor<GnNodes>;
/// The graph network's twin critic (`GnCritic::new`: GN, the PyTorch peer's; `interaction`:
/// IN).
pub type GnCritic = SetCritic<GnNodes>;

/// The node rows of GN and IN, (batch * n) x width, row `b * n + i`, after the edge stage
/// shared by the twin critics: actor `[body, obj_i, agg_i]`, critic `[act, body, obj_i,
/// agg_i]` ([`Graph::node_inputs`]).
#[derive(Clone, Debug)]
pub struct GnNodes {
    edges: EdgeInputs,
    /// The edge MLP and the pooling of each node's incoming edges.
    edge_set: PooledSet,
    /// A critic's rows.
    with_action: bool,
}

/// The edge stage's activations.
#[derive(Clone, Debug, Default)]
pub struct EdgeTape {
    edges: RowsTape<()>,
    /// Its pooled rows are the per-node aggregates, (batch * n) x h.
    edge_set: PooledSetTape,
}

impl GnNodes {
    /// GN (`edge_globals`) or IN: the edge stage registered first in a new layout (`mp`,
    /// `edge_att`), then the node MLP `phi` to `node_factor` times the node width, pooled by
    /// `node_att`; two copies of the MLP in the critic.
    pub(super) fn build_with(
        dims: Dims,
        pooling: Pooling,
        critic: bool,
        edge_globals: bool,
    ) -> (GnNodes, Layout, SetSpec) {
        let graph = if edge_globals {
            Graph::new(dims)
        } else {
            Graph::interaction(dims)
        };
        let edge_out = if edge_globals {
            edge_out(&graph)
        } else {
            3 * graph.edge_local()
        };
        let edges = EdgeInputs::new(graph, edge_globals, critic);
        let mut layout = Layout::new();
        let edge_spec = SetSpec::edges(edge_out, false, pooling);
        let edge_set = PooledSet::new(&mut layout, &edge_spec, edges.width());
        let nodes = GnNodes {
            edges,
            edge_set,
            with_action: critic,
        };
        let spec = SetSpec::nodes(dims, nodes.width(), false, pooling);
        (nodes, layout, spec)
    }
}

/// GN, the full graph network.
impl SetArch for GnNodes {
    fn build(dims: Dims, pooling: Pooling, critic: bool) -> (GnNodes, Layout, SetSpec) {
        GnNodes::build_with(dims, pooling, critic, true)
    }
}

impl GnActor {
    /// The interaction network (IN): no globals in the edge input.
    pub fn interaction(dims: Dims) -> GnActor {
        GnActor::with_options(dims, false, Pooling::Attention)
    }

    /// GN (`edge_globals`) or IN with the separate wiring, pooling every set with `pooling`.
    pub fn with_options(dims: Dims, edge_globals: bool, pooling: Pooling) -> GnActor {
        assert!(
            edge_globals || dims.in_wiring == InWiring::Separate,
            "IN's shared wiring has no actor edge stage: its actor is InSharedActor"
        );
        SetActor::assemble(GnNodes::build_with(dims, pooling, false, edge_globals))
    }
}

impl GnCritic {
    /// The interaction network (IN): no globals (no body, no action) in the edge input.
    pub fn interaction(dims: Dims) -> GnCritic {
        GnCritic::with_options(dims, false, Pooling::Attention)
    }

    /// GN (`edge_globals`) or IN (either wiring), pooling every set with `pooling`.
    pub fn with_options(dims: Dims, edge_globals: bool, pooling: Pooling) -> GnCritic {
        SetCritic::assemble(GnNodes::build_with(dims, pooling, true, edge_globals))
    }
}

impl SetInputs for GnNodes {
    type Tape = EdgeTape;

    fn dims(&self) -> Dims {
        self.edges.graph.dims
    }

    fn per_sample(&self) -> usize {
        self.edges.graph.dims.n_obj
    }

    fn width(&self) -> usize {
        let lead = if self.with_action { DIM_ACT } else { 0 };
        lead + DIM_BODY + DIM_OBJ + self.edge_set.out()
    }

    fn forward(
        &self,
        p: &[f32],
        x: &GoalObs,
        act: Option<&[f32]>,
        t: &mut EdgeTape,
        rows: &mut [f32],
    ) {
        let (graph, h) = (&self.edges.graph, self.edge_set.out());
        self.edges.gather(p, x, act, &mut t.edges);
        // Node i's incoming edges are consecutive rows: one set of n - 1 per (sample, node).
        let sets = x.batch * graph.dims.n_obj;
        let edge_rows = &t.edges.rows;
        let agg = self
            .edge_set
            .forward(p, edge_rows, sets, graph.per_node(), &mut t.edge_set);
        graph.node_inputs(x, act, agg, h, rows);
    }

    fn action_col(&self) -> Option<usize> {
        // The action comes first in the node rows.
        self.with_action.then_some(0)
    }

    /// The aggregate's gradient always flows back to the edge stage.
    fn wants_d_rows(&self, _d_act: bool) -> bool {
        true
    }

    fn backward(
        &self,
        p: &[f32],
        grad: Option<&mut [f32]>,
        b: usize,
        t: &mut EdgeTape,
        d_rows: &[f32],
        mut d_act: Option<&mut [f32]>,
    ) {
        let (w, h) = (self.width(), self.edge_set.out());
        // The aggregate is the last h columns of the node rows.
        let (_, d_agg) = self.edge_set.pooled_and_grad(&mut t.edge_set);
        take_cols(d_rows, w, w - h, h, b * self.per_sample(), d_agg);
        if let Some(da) = d_act.as_deref_mut() {
            self.action_grad(d_rows, b, da, false);
        }
        // The edge stage; without globals the action never reaches the edges.
        let want_dx = self.edges.size_d_rows(&mut t.edges, b, d_act.is_some());
        let d_edges = maybe(&mut t.edges.d_rows, want_dx);
        let edge_rows = &t.edges.rows;
        self.edge_set
            .backward(p, grad, edge_rows, &mut t.edge_set, d_edges, false);
        if let Some(da) = d_act {
            // Adds the edges' share to the node rows'.
            self.edges.action_grad(&t.edges.d_rows, b, da, true);
        }
    }
}
