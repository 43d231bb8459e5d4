//! Relation network: the edge MLP on every directed edge, self-attention over all edges of a
//! sample, summed, then the readout. The twin Q heads read the same pooled vector. It can pool
//! with a sum instead of attention (the ablation). With [`Dims::stacked_mlp`] (the paper's RN,
//! docs/learning.md#matched-capacity) a second edge MLP, `mp_stack`, is stacked after the
//! first, shared by the twin critics like the first.
//!
//! The set of a sample is its edge rows ([`EdgeInputs`], with the globals): actor
//! `[body, edge goal, obj_i, obj_j]` (18 values for 5 blocks and positions), critic
//! `[body, act, edge goal, obj_i, obj_j]` (22); the edge MLP maps them to 54.

use super::graph::{EdgeInputs, Graph};
use super::pool::{Pooling, SetSpec};
use super::set_net::{SetActor, SetArch, SetCritic};
use super::Dims;
use crate::learn::nn::Layout;

/// The relation network's actor (`RnActor::new`: the PyTorch peer's).
pub type RnActor = SetActor<EdgeInputs>;
/// The relation network's twin critic (`RnCritic::new`: the PyTorch peer's).
pub type RnCritic = SetCritic<EdgeInputs>;

/// The edge MLP's output width: 3x the actor's edge input (54 for every network).
pub(crate) fn edge_out(graph: &Graph) -> usize {
    3 * graph.edge_width(false)
}

/// RN: the edge rows with the globals, the edge MLP `mp` (and `mp_stack`) pooled by `edge_att`,
/// one set for both Q heads.
impl SetArch for EdgeInputs {
    fn build(dims: Dims, pooling: Pooling, critic: bool) -> (EdgeInputs, Layout, SetSpec) {
        let graph = Graph::new(dims);
        let spec = SetSpec::edges(edge_out(&graph), dims.stacked_mlp, pooling);
        (EdgeInputs::new(graph, true, critic), Layout::new(), spec)
    }
}
