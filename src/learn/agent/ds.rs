//! Deep sets: no edge update. The node MLP on `[globals, node i, the goal entries of block i]`
//! for every block, self-attention over the nodes, summed, then the readout. The twin critics
//! share the node attention; the node MLP and the readout are two copies (as in GN). With
//! matched capacity ([`Dims::matched`]) a second node MLP is stacked after the first (`phi_stack`;
//! `phi1_stack` and `phi2_stack` in the critic, two copies like the first).
//!
//! Block i's goal entries are its `3 (n - 1)` semantic entries of `g - ag` (its close entries
//! and the above entries in both directions), in ascending goal index
//! ([`crate::sim::goals::GoalLayout::block_entries`]); continuous goals give its 3 coordinates. That order follows the *other* blocks' labels, and a
//! position's meaning (say "i above j" or "j above i") depends on i: unlike RN, GN and IN, the
//! network is therefore not invariant to relabelling the blocks unless `g = ag`.

use super::graph::sum_action_grad;
use super::heads::{q_head, Stacked, StackedTape};
use super::pool::{Pooling, SetPool};
use super::{
    Actor, ActorHead, ActorHeadTape, Critic, Dims, GoalObs, DIM_ACT, DIM_BODY, DIM_OBJ, HIDDEN,
};
use crate::learn::nn::{ensure_len, AttentionTape, Layout, Mlp, MlpTape};

/// The node inputs of deep sets.
#[derive(Clone, Debug)]
struct DsNodes {
    dims: Dims,
    /// Goal indices of each block, ascending ([`Dims::block_goal_entries`]).
    entries: Vec<Vec<usize>>,
}

impl DsNodes {
    fn new(dims: Dims) -> DsNodes {
        let entries = (0..dims.n_obj)
            .map(|i| dims.block_goal_entries(i))
            .collect();
        DsNodes { dims, entries }
    }

    /// Node input width: `[act (critic only), body, obj_i, goal entries of i]`.
    fn width(&self, with_action: bool) -> usize {
        let lead = if with_action { DIM_ACT } else { 0 };
        lead + DIM_BODY + DIM_OBJ + self.dims.block_goal()
    }

    /// (batch * n) x width, row `b * n + i`; the critic's action comes first, as in GN's node
    /// input.
    fn inputs(&self, x: &GoalObs, act: Option<&[f32]>, out: &mut [f32]) {
        let (d_obs, d_goal, n) = (self.dims.obs(), self.dims.goal(), self.dims.n_obj);
        let w = self.width(act.is_some());
        for b in 0..x.batch {
            let obs = &x.obs[b * d_obs..(b + 1) * d_obs];
            let (g, ag) = (
                &x.g[b * d_goal..(b + 1) * d_goal],
                &x.ag[b * d_goal..(b + 1) * d_goal],
            );
            for i in 0..n {
                let r = b * n + i;
                let row = &mut out[r * w..(r + 1) * w];
                let mut c = 0;
                if let Some(a) = act {
                    row[..DIM_ACT].copy_from_slice(&a[b * DIM_ACT..(b + 1) * DIM_ACT]);
                    c += DIM_ACT;
                }
                row[c..c + DIM_BODY].copy_from_slice(&obs[..DIM_BODY]);
                c += DIM_BODY;
                let o = DIM_BODY + DIM_OBJ * i;
                row[c..c + DIM_OBJ].copy_from_slice(&obs[o..o + DIM_OBJ]);
                c += DIM_OBJ;
                for (v, &k) in row[c..].iter_mut().zip(&self.entries[i]) {
                    *v = g[k] - ag[k];
                }
            }
        }
    }
}

#[derive(Clone, Debug)]
pub struct DsActor {
    nodes: DsNodes,
    layout: Layout,
    /// The node MLP, and the stacked one with matched capacity.
    phi: Stacked,
    node_att: SetPool,
    rho: ActorHead,
}

#[derive(Clone, Debug, Default)]
pub struct DsActorTape {
    node_in: Vec<f32>,
    phi: StackedTape,
    att: AttentionTape<f32>,
    pooled: Vec<f32>,
    head: ActorHeadTape,
    d_pooled: Vec<f32>,
    d_nodes: Vec<f32>,
}

impl DsActor {
    pub fn new(dims: Dims) -> DsActor {
        DsActor::with_pooling(dims, Pooling::Attention)
    }

    pub fn with_pooling(dims: Dims, pooling: Pooling) -> DsActor {
        let nodes = DsNodes::new(dims);
        let mut layout = Layout::new();
        let node_in = nodes.width(false); // 37 for 5 blocks
        let phi = Stacked::new(
            &mut layout,
            "phi.",
            node_in,
            dims.node_factor * node_in,
            dims.matched,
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
        DsActor {
            nodes,
            layout,
            phi,
            node_att,
            rho,
        }
    }
}

impl Actor for DsActor {
    type Tape = DsActorTape;

    fn layout(&self) -> &Layout {
        &self.layout
    }

    fn dims(&self) -> Dims {
        self.nodes.dims
    }

    fn forward(&self, p: &[f32], x: &GoalObs, t: &mut DsActorTape) {
        let (b, n) = (x.batch, self.nodes.dims.n_obj);
        ensure_len(&mut t.node_in, b * n * self.phi.inp());
        ensure_len(&mut t.pooled, b * self.node_att.h);
        self.nodes.inputs(x, None, &mut t.node_in);
        let nodes = self.phi.forward(p, &t.node_in, b * n, &mut t.phi);
        self.node_att
            .forward(p, nodes, b, n, &mut t.att, &mut t.pooled);
        self.rho.forward(p, &t.pooled, b, &mut t.head);
    }

    fn head<'t>(&self, t: &'t DsActorTape, batch: usize) -> (&'t [f32], &'t [f32]) {
        let k = batch * DIM_ACT;
        (&t.head.mean[..k], &t.head.log_std[..k])
    }

    fn backward(
        &self,
        p: &[f32],
        grad: &mut [f32],
        b: usize,
        t: &mut DsActorTape,
        d_mean: &[f32],
        d_log_std: &[f32],
    ) {
        let (n, hn) = (self.nodes.dims.n_obj, self.node_att.h);
        ensure_len(&mut t.d_pooled, b * hn);
        ensure_len(&mut t.d_nodes, b * n * hn);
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
            self.phi.output(&t.phi, b * n),
            b,
            n,
            &mut t.att,
            &t.d_pooled,
            Some(&mut t.d_nodes),
            false,
        );
        self.phi.backward(
            p,
            Some(grad),
            &t.node_in,
            b * n,
            &mut t.phi,
            &t.d_nodes,
            None,
            false,
        );
    }
}

#[derive(Clone, Debug)]
pub struct DsCritic {
    nodes: DsNodes,
    layout: Layout,
    phi: [Stacked; 2],
    node_att: SetPool,
    rho: [Mlp; 2],
}

#[derive(Clone, Debug, Default)]
pub struct DsCriticTape {
    node_in: Vec<f32>,
    phi: [StackedTape; 2],
    att: [AttentionTape<f32>; 2],
    pooled: [Vec<f32>; 2],
    rho: [MlpTape<f32>; 2],
    d_pooled: Vec<f32>,
    d_nodes: Vec<f32>,
    d_node_in: Vec<f32>,
}

impl DsCritic {
    pub fn new(dims: Dims) -> DsCritic {
        DsCritic::with_pooling(dims, Pooling::Attention)
    }

    pub fn with_pooling(dims: Dims, pooling: Pooling) -> DsCritic {
        let nodes = DsNodes::new(dims);
        let mut layout = Layout::new();
        let node_in = nodes.width(true); // 41 for 5 blocks
        let phi = |layout: &mut Layout, prefix: &str| {
            let out = dims.node_factor * node_in;
            Stacked::new(layout, prefix, node_in, out, dims.matched)
        };
        let phi1 = phi(&mut layout, "phi1.");
        let phi2 = phi(&mut layout, "phi2.");
        let node_att = SetPool::new(
            &mut layout,
            "node_att.",
            dims.node_factor * node_in,
            pooling,
        );
        let rho1 = q_head(&mut layout, "rho1.", dims.node_factor * node_in);
        let rho2 = q_head(&mut layout, "rho2.", dims.node_factor * node_in);
        DsCritic {
            nodes,
            layout,
            phi: [phi1, phi2],
            node_att,
            rho: [rho1, rho2],
        }
    }
}

impl Critic for DsCritic {
    type Tape = DsCriticTape;

    fn layout(&self) -> &Layout {
        &self.layout
    }

    fn dims(&self) -> Dims {
        self.nodes.dims
    }

    fn forward(&self, p: &[f32], x: &GoalObs, act: &[f32], t: &mut DsCriticTape) {
        let (b, n) = (x.batch, self.nodes.dims.n_obj);
        ensure_len(&mut t.node_in, b * n * self.phi[0].inp());
        self.nodes.inputs(x, Some(act), &mut t.node_in);
        for k in 0..2 {
            ensure_len(&mut t.pooled[k], b * self.node_att.h);
            let nodes = self.phi[k].forward(p, &t.node_in, b * n, &mut t.phi[k]);
            // The same node attention for both critics, each with its own activations.
            self.node_att
                .forward(p, nodes, b, n, &mut t.att[k], &mut t.pooled[k]);
            self.rho[k].forward(p, &t.pooled[k], b, &mut t.rho[k]);
        }
    }

    fn q<'t>(&self, t: &'t DsCriticTape, batch: usize) -> (&'t [f32], &'t [f32]) {
        (&t.rho[0].acts[1][..batch], &t.rho[1].acts[1][..batch])
    }

    fn backward(
        &self,
        p: &[f32],
        mut grad: Option<&mut [f32]>,
        b: usize,
        t: &mut DsCriticTape,
        dq1: &[f32],
        dq2: &[f32],
        d_act: Option<&mut [f32]>,
    ) {
        let n = self.nodes.dims.n_obj;
        let (hn, hin) = (self.node_att.h, self.phi[0].inp());
        ensure_len(&mut t.d_pooled, b * hn);
        ensure_len(&mut t.d_nodes, b * n * hn);
        let want_dx = d_act.is_some();
        if want_dx {
            ensure_len(&mut t.d_node_in, b * n * hin);
        }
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
                self.phi[k].output(&t.phi[k], b * n),
                b,
                n,
                &mut t.att[k],
                &t.d_pooled,
                Some(&mut t.d_nodes),
                false,
            );
            // Both node MLPs read the same node input: their input gradients add up.
            self.phi[k].backward(
                p,
                grad.as_deref_mut(),
                &t.node_in,
                b * n,
                &mut t.phi[k],
                &t.d_nodes,
                super::maybe(&mut t.d_node_in, want_dx),
                k == 1,
            );
        }
        if let Some(da) = d_act {
            // Node input [act, body, obj, goal entries]: the action is the first 4 columns.
            sum_action_grad(&t.d_node_in, hin, 0, n, b, da, false);
        }
    }
}
