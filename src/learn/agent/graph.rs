//! The object graph (docs/learning.md#graph-networks) and the network inputs gathered from it.
//!
//! One node per block; directed edges (i, j), i != j, in ordered-pair order
//! (0,1), (0,2), ..., (1,0), (1,2), ...; edge (i, j) is aggregated into node i, so node i's
//! edges are rows `(n - 1) i .. (n - 1) (i + 1)` of the edge matrix. Edge (i, j) carries the
//! goal entries relating i and j of `g - ag`: semantic `[close{i,j}, above(i,j)]`, continuous
//! block i's three target-minus-achieved coordinates (IN's shared wiring: block i's, then
//! block j's, [`Graph::interaction`]).
//!
//! [`EdgeInputs`] gathers the edge rows: RN's set, and the input of GN's and IN's edge stage.

use super::set_net::SetInputs;
use super::{Dims, GoalObs, InWiring, DIM_ACT, DIM_BODY, DIM_OBJ};
use crate::sim::goals::{GoalKind, GoalLayout};

/// Index tables of the fully connected graph on `n` blocks.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Graph {
    pub dims: Dims,
    /// (sender i, receiver j) of each edge.
    pub edges: Vec<(usize, usize)>,
    /// Goal indices of each edge, [`Graph::edge_goal_len`] per edge, flattened: semantic
    /// `[close{i,j}, above(i,j)]`, continuous block i's three coordinates (and block j's).
    pub edge_goal: Vec<usize>,
    /// Continuous goals: the edge carries both blocks' coordinates, not only block i's.
    both_blocks: bool,
}

impl Graph {
    /// The graph of RN, GN, and IN with the separate wiring: a continuous edge (i, j) carries
    /// block i's coordinates.
    pub fn new(dims: Dims) -> Graph {
        Graph::with_edge_goals(dims, false)
    }

    /// IN's graph: with the shared wiring (the authors' code) a continuous edge (i, j) carries
    /// both blocks' coordinates, block i's then block j's (6 values); otherwise
    /// [`Graph::new`]'s.
    pub fn interaction(dims: Dims) -> Graph {
        let both = dims.in_wiring == InWiring::Shared && dims.goal_kind == GoalKind::Continuous;
        Graph::with_edge_goals(dims, both)
    }

    fn with_edge_goals(dims: Dims, both_blocks: bool) -> Graph {
        let n = dims.n_obj;
        // The goal's own index formulas: the graph reads the entries the goal layout defines.
        let layout = GoalLayout { n_blocks: n };
        let mut edges = Vec::new();
        let mut edge_goal = Vec::new();
        for i in 0..n {
            for j in 0..n {
                if i != j {
                    edges.push((i, j));
                    match dims.goal_kind {
                        GoalKind::Semantic => {
                            edge_goal.extend([layout.close_index(i, j), layout.above_index(i, j)])
                        }
                        GoalKind::Continuous => {
                            edge_goal.extend(3 * i..3 * i + 3);
                            if both_blocks {
                                edge_goal.extend(3 * j..3 * j + 3);
                            }
                        }
                    }
                }
            }
        }
        Graph {
            dims,
            edges,
            edge_goal,
            both_blocks,
        }
    }

    /// Goal values on each edge: [`Dims::edge_goal`], twice that with both blocks'
    /// coordinates.
    pub fn edge_goal_len(&self) -> usize {
        if self.both_blocks {
            2 * self.dims.edge_goal()
        } else {
            self.dims.edge_goal()
        }
    }

    /// Edge width besides the globals: the edge goal and both blocks' features (8 for
    /// semantic goals and positions, 9 continuous, 12 with both blocks' coordinates; 32 / 33 /
    /// 36 with all 15 features).
    pub fn edge_local(&self) -> usize {
        self.edge_goal_len() + 2 * self.dims.edge_features.per_block()
    }

    /// Edges per node (the size of each node's incoming set).
    pub fn per_node(&self) -> usize {
        self.dims.n_obj - 1
    }

    /// Edge input width: globals (body, plus the action for a critic) and
    /// [`Graph::edge_local`].
    pub fn edge_width(&self, with_action: bool) -> usize {
        DIM_BODY + if with_action { DIM_ACT } else { 0 } + self.edge_local()
    }

    /// Edge inputs, (batch * edges) x width, row `b * edges + e`:
    /// `[body, act (critic only), edge goal of g - ag, obj_i, obj_j]` (obj: the block's
    /// position, or all 15 features).
    pub fn edge_inputs(&self, x: &GoalObs, act: Option<&[f32]>, out: &mut [f32]) {
        self.write_edges(x, true, act, out);
    }

    /// Edge inputs without globals (the interaction network's), (batch * edges) x
    /// [`Graph::edge_local`]: `[edge goal of g - ag, obj_i, obj_j]`.
    pub fn edge_inputs_local(&self, x: &GoalObs, out: &mut [f32]) {
        self.write_edges(x, false, None, out);
    }

    fn write_edges(&self, x: &GoalObs, body: bool, act: Option<&[f32]>, out: &mut [f32]) {
        let (d_obs, d_goal, ne) = (self.dims.obs(), self.dims.goal(), self.edges.len());
        let w = if body {
            self.edge_width(act.is_some())
        } else {
            self.edge_local()
        };
        let (gw, ow) = (self.edge_goal_len(), self.dims.edge_features.per_block());
        for b in 0..x.batch {
            let obs = &x.obs[b * d_obs..(b + 1) * d_obs];
            let (g, ag) = (
                &x.g[b * d_goal..(b + 1) * d_goal],
                &x.ag[b * d_goal..(b + 1) * d_goal],
            );
            for (e, (&(i, j), gi)) in self
                .edges
                .iter()
                .zip(self.edge_goal.chunks_exact(gw))
                .enumerate()
            {
                let row = &mut out[(b * ne + e) * w..(b * ne + e + 1) * w];
                let mut c = 0;
                if body {
                    row[..DIM_BODY].copy_from_slice(&obs[..DIM_BODY]);
                    c += DIM_BODY;
                }
                // Edge input: the action comes right after the body (critic).
                if let Some(a) = act {
                    row[c..c + DIM_ACT].copy_from_slice(&a[b * DIM_ACT..(b + 1) * DIM_ACT]);
                    c += DIM_ACT;
                }
                for (v, &k) in row[c..c + gw].iter_mut().zip(gi) {
                    *v = g[k] - ag[k];
                }
                c += gw;
                row[c..c + ow].copy_from_slice(&obs[block(i)..block(i) + ow]);
                row[c + ow..c + 2 * ow].copy_from_slice(&obs[block(j)..block(j) + ow]);
            }
        }
    }

    /// Node inputs, (batch * n) x width, row `b * n + i`: actor `[body, obj_i, agg_i]`, critic
    /// `[act, body, obj_i, agg_i]` (the action comes *first* here, unlike the edge input);
    /// `agg` is (batch * n) x `agg_w`.
    pub fn node_inputs(
        &self,
        x: &GoalObs,
        act: Option<&[f32]>,
        agg: &[f32],
        agg_w: usize,
        out: &mut [f32],
    ) {
        let (d_obs, n) = (self.dims.obs(), self.dims.n_obj);
        let lead = if act.is_some() { DIM_ACT } else { 0 };
        let w = lead + DIM_BODY + DIM_OBJ + agg_w;
        for b in 0..x.batch {
            let obs = &x.obs[b * d_obs..(b + 1) * d_obs];
            for i in 0..n {
                let r = b * n + i;
                let row = &mut out[r * w..(r + 1) * w];
                if let Some(a) = act {
                    row[..DIM_ACT].copy_from_slice(&a[b * DIM_ACT..(b + 1) * DIM_ACT]);
                }
                let mut c = lead;
                row[c..c + DIM_BODY].copy_from_slice(&obs[..DIM_BODY]);
                c += DIM_BODY;
                row[c..c + DIM_OBJ].copy_from_slice(&obs[block(i)..block(i) + DIM_OBJ]);
                c += DIM_OBJ;
                row[c..].copy_from_slice(&agg[r * agg_w..(r + 1) * agg_w]);
            }
        }
    }
}

/// The edge rows of a network, (batch * edges) x width: with the globals
/// ([`Graph::edge_inputs`]: RN, GN) or without ([`Graph::edge_inputs_local`]: IN).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct EdgeInputs {
    pub graph: Graph,
    /// The body first, and a critic's action right after it (RN, GN); or neither (IN).
    globals: bool,
    /// A critic's rows.
    with_action: bool,
}

impl EdgeInputs {
    /// The edge rows of `graph`: with the globals or without, a critic's (`with_action`) or an
    /// actor's.
    pub fn new(graph: Graph, globals: bool, with_action: bool) -> EdgeInputs {
        EdgeInputs {
            graph,
            globals,
            with_action,
        }
    }
}

impl SetInputs for EdgeInputs {
    type Tape = ();

    fn dims(&self) -> Dims {
        self.graph.dims
    }

    fn per_sample(&self) -> usize {
        self.graph.edges.len()
    }

    fn width(&self) -> usize {
        if self.globals {
            self.graph.edge_width(self.with_action)
        } else {
            self.graph.edge_local()
        }
    }

    fn forward(&self, _: &[f32], x: &GoalObs, act: Option<&[f32]>, _: &mut (), rows: &mut [f32]) {
        if self.globals {
            self.graph.edge_inputs(x, act, rows);
        } else {
            self.graph.edge_inputs_local(x, rows);
        }
    }

    fn action_col(&self) -> Option<usize> {
        // The action comes right after the body.
        (self.globals && self.with_action).then_some(DIM_BODY)
    }
}

/// Offset of block i's features in the observation.
fn block(i: usize) -> usize {
    DIM_BODY + DIM_OBJ * i
}

/// `d_act[b] (+)= sum over the `per` rows of sample b of columns `col .. col + 4` of `d_in``
/// (rows of width `w`): the backward of broadcasting the action to every edge or node.
pub fn sum_action_grad(
    d_in: &[f32],
    w: usize,
    col: usize,
    per: usize,
    batch: usize,
    d_act: &mut [f32],
    accumulate: bool,
) {
    for b in 0..batch {
        let da = &mut d_act[b * DIM_ACT..(b + 1) * DIM_ACT];
        if !accumulate {
            da.fill(0.0);
        }
        for r in b * per..(b + 1) * per {
            for (d, &v) in da.iter_mut().zip(&d_in[r * w + col..r * w + col + DIM_ACT]) {
                *d += v;
            }
        }
    }
}

/// Copy columns `col .. col + width` of `src` (rows of width `w`) into the dense `dst`.
pub fn take_cols(src: &[f32], w: usize, col: usize, width: usize, rows: usize, dst: &mut [f32]) {
    for r in 0..rows {
        dst[r * width..(r + 1) * width].copy_from_slice(&src[r * w + col..r * w + col + width]);
    }
}
