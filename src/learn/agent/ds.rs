//! Deep sets: no edge update. The node MLP on `[globals, node i, the goal entries of block i]`
//! for every block, self-attention over the nodes, summed, then the readout. The twin critics
//! share the node attention; the node MLP and the readout are two copies (as in GN). With
//! [`Dims::stacked_mlp`] (the paper's DS, docs/learning.md#matched-capacity) a second node MLP
//! is stacked after the first (`phi_stack`; `phi1_stack` and `phi2_stack` in the critic, two
//! copies like the first).
//!
//! Block i's goal entries are its `3 (n - 1)` semantic entries of `g - ag` (its close entries
//! and the above entries in both directions), in ascending goal index
//! ([`crate::sim::goals::GoalLayout::block_entries`]); continuous goals give its 3 coordinates. That order follows the *other* blocks' labels, and a
//! position's meaning (say "i above j" or "j above i") depends on i: unlike RN, GN and IN, the
//! network is therefore not invariant to relabelling the blocks unless `g = ag`.

use super::pool::{Pooling, SetSpec};
use super::set_net::{SetActor, SetArch, SetCritic, SetInputs};
use super::{Dims, GoalObs, DIM_ACT, DIM_BODY, DIM_OBJ};
use crate::learn::nn::Layout;

/// The deep-sets actor.
pub type DsActor = SetActor<DsNodes>;
/// The deep-sets twin critic.
pub type DsCritic = SetCritic<DsNodes>;

/// The node rows of deep sets, (batch * n) x width, row `b * n + i`:
/// `[act (critic only), body, obj_i, goal entries of i]` (37 values for 5 blocks, 41 with the
/// action); the critic's action comes first, as in GN's node rows.
#[derive(Clone, Debug)]
pub struct DsNodes {
    dims: Dims,
    /// Goal indices of each block, ascending ([`Dims::block_goal_entries`]).
    entries: Vec<Vec<usize>>,
    /// A critic's rows.
    with_action: bool,
}

/// DS: the node MLP `phi` (and `phi_stack`) to `node_factor` times the node width, pooled by
/// `node_att`; two copies of the MLP in the critic.
impl SetArch for DsNodes {
    fn build(dims: Dims, pooling: Pooling, critic: bool) -> (DsNodes, Layout, SetSpec) {
        let entries = (0..dims.n_obj)
            .map(|i| dims.block_goal_entries(i))
            .collect();
        let nodes = DsNodes {
            dims,
            entries,
            with_action: critic,
        };
        let spec = SetSpec::nodes(dims, nodes.width(), dims.stacked_mlp, pooling);
        (nodes, Layout::new(), spec)
    }
}

impl SetInputs for DsNodes {
    type Tape = ();

    fn dims(&self) -> Dims {
        self.dims
    }

    fn per_sample(&self) -> usize {
        self.dims.n_obj
    }

    fn width(&self) -> usize {
        let lead = if self.with_action { DIM_ACT } else { 0 };
        lead + DIM_BODY + DIM_OBJ + self.dims.block_goal()
    }

    fn forward(&self, _: &[f32], x: &GoalObs, act: Option<&[f32]>, _: &mut (), out: &mut [f32]) {
        let (d_obs, d_goal, n) = (self.dims.obs(), self.dims.goal(), self.dims.n_obj);
        let w = self.width();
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

    fn action_col(&self) -> Option<usize> {
        self.with_action.then_some(0)
    }
}
