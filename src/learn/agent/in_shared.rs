//! The interaction network's shared wiring, the authors' code's (docs/learning.md#in): the
//! actor has no edge stage of its own. Its node rows `[body, obj_i, agg_i]` take the per-node
//! aggregates `agg_i` of the online critic's edge stage (NN_edge `mp` and the edge attention
//! `edge_att`) on the actor's own input: IN's edge rows hold no globals, so the critic's edge
//! stage sees the same rows for the actor's observation as for its own. No gradient of the
//! actor's loss reaches that stage; the critic's loss alone trains it. The target critic reads
//! the online edge stage too: [`super::Sac::step`] keeps the target's copy equal to the online
//! one instead of averaging it.
//!
//! The critic is IN's ([`super::GnCritic::with_options`] without edge globals), whose edges
//! for continuous goals carry both blocks' target-minus-achieved coordinates in this wiring
//! ([`Graph::interaction`](super::graph::Graph::interaction)). Past its rows the actor is
//! IN's: the node MLP `phi`, `node_att`, the readout `rho`; its layout holds only those.

use std::ops::Range;

use super::gn::{EdgeTape, GnNodes};
use super::pool::Pooling;
use super::set_net::{SetActor, SetInputs};
use super::{Dims, GoalObs, InWiring};
use crate::learn::nn::Layout;

/// IN's actor in the shared wiring.
pub type InSharedActor = SetActor<CriticEdgeNodes>;

/// The actor's node rows, (batch * n) x width, row `b * n + i`: `[body, obj_i, agg_i]`, with
/// `agg_i` from the critic's edge stage, which reads the critic's parameters.
#[derive(Clone, Debug)]
pub struct CriticEdgeNodes {
    /// IN's node rows of an actor, their edge stage at the offsets it has in the critic.
    nodes: GnNodes,
    /// Where the edge stage lies in the critic's parameters.
    critic_params: Range<usize>,
}

impl InSharedActor {
    /// The shared wiring's actor, pooling with attention.
    pub fn new(dims: Dims) -> InSharedActor {
        InSharedActor::with_pooling(dims, Pooling::Attention)
    }

    /// The shared wiring's actor, pooling every set with `pooling`.
    pub fn with_pooling(dims: Dims, pooling: Pooling) -> InSharedActor {
        assert_eq!(
            dims.in_wiring,
            InWiring::Shared,
            "the shared wiring's actor"
        );
        // IN's critic registers its edge stage first, in a layout of its own: built the same
        // way, the stage here lies where it lies in the critic. The actor's own layout starts
        // empty, for the node stage and the readout.
        let (nodes, edge_stage, spec) = GnNodes::build_with(dims, pooling, false, false);
        let inputs = CriticEdgeNodes {
            nodes,
            critic_params: 0..edge_stage.len(),
        };
        SetActor::assemble((inputs, Layout::new(), spec))
    }
}

impl SetInputs for CriticEdgeNodes {
    type Tape = EdgeTape;

    fn dims(&self) -> Dims {
        self.nodes.dims()
    }

    fn per_sample(&self) -> usize {
        self.nodes.per_sample()
    }

    fn width(&self) -> usize {
        self.nodes.width()
    }

    /// `p` is the critic's parameters ([`SetInputs::critic_params`]).
    fn forward(
        &self,
        p: &[f32],
        x: &GoalObs,
        act: Option<&[f32]>,
        tape: &mut EdgeTape,
        rows: &mut [f32],
    ) {
        self.nodes.forward(p, x, act, tape, rows);
    }

    fn action_col(&self) -> Option<usize> {
        None
    }

    fn critic_params(&self) -> Range<usize> {
        self.critic_params.clone()
    }

    // The default backward: no gradient flows into the critic's edge stage.
}
