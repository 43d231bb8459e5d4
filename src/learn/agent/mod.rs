//! The learner: SAC with twin critics for the Flat, RN, GN, IN and DS actor-critics of
//! docs/learning.md (semantic goals, block positions on the edges, node width 2x), on
//! the hand-written layer in [`crate::learn::nn`].
//!
//! The networks reproduce the PyTorch peer of the same networks (`peers/sac_update.py`)
//! exactly: same feature order, same parameter names and shapes (`state_dict`), so its weights
//! load directly and the committed reference update (`fixtures/reference/`, made by an earlier
//! peer of the same networks) can be replayed to float tolerance. [`Sac::update`] is one gradient step, readable top to bottom.
//!
//! The PyTorch peer's networks (semantic goals, block positions on the edges, node width 2x,
//! single MLPs) and IN and DS at the same widths:
//!
//! | arch | actor | critic |
//! | --- | --- | --- |
//! | GN | 234,956 | 356,884 |
//! | RN | 46,758 | 60,320 |
//! | Flat | 97,544 | 193,538 |
//! | IN, separate | 115,066 | 193,670 |
//! | DS | 72,202 | 133,886 |
//!
//! IN and DS have no PyTorch peer; they follow GN's conventions (module names, feature order,
//! init) and are checked by finite differences. Every graph network can pool its sets with a
//! sum instead of attention ([`Pooling::Sum`], the ablation), which drops the attention
//! parameters.
//!
//! The paper's agents (the authors' experiment branches, docs/learning.md#matched-capacity and
//! docs/learning.md#in) stack a second edge MLP in RN and a second node MLP in DS
//! ([`Dims::stacked_mlp`], the paper's "matched capacity"), and IN's actor has no edge stage of
//! its own but reads the critic's ([`InWiring::Shared`], [`InSharedActor`]); Flat keeps the
//! peer's two hidden layers, a third is a setting ([`Dims::flat_hidden_layers`]). At the peer's
//! widths:
//!
//! | arch | actor | critic |
//! | --- | --- | --- |
//! | RN, stacked | 74,716 | 88,278 |
//! | DS, stacked | 110,420 | 218,530 |
//! | IN, shared | 104,194 | 193,670 |
//! | Flat, 3 hidden layers (not the paper's) | 163,336 | 325,122 |
//!
//! RN, DS, GN and IN are one pipeline (`set_net.rs`): per sample a set of rows (RN's edges, the
//! nodes of the others; GN's and IN's node rows hold the output of an edge stage, for IN's shared
//! actor the critic's), a stacked
//! MLP on every row, pooled (`PooledSet`, `pool.rs`), then the actor head or the twin Q heads
//! (`heads.rs`). Each architecture's file states only its inputs and wiring (`SetArch`).
//!
//! [`parameter_table`] (`autotelic nets`) lists every architecture under every setting: all 15
//! block features on the edges and node width 3x (the paper's semantic runs), continuous goals,
//! sum pooling, the stacked MLP, Flat's layers, IN's wiring.

mod bench;
mod ds;
mod flat;
mod gn;
pub mod graph;
mod heads;
mod in_shared;
mod nets;
mod pool;
mod rn;
mod sac;
mod set_net;

pub use bench::{
    bench_actor_forward, bench_sac_updates, bench_sac_updates_with, random_batch, OwnedBatch,
    SacThroughput,
};
pub use ds::{DsActor, DsCritic};
pub use flat::{FlatActor, FlatCritic};
pub use gn::{GnActor, GnCritic};
pub use heads::{ActorHead, ActorHeadTape};
pub use in_shared::InSharedActor;
pub use nets::{layouts, param_counts, parameter_table};
pub use pool::Pooling;
pub use rn::{RnActor, RnCritic};
pub use sac::{
    part_ranges, split_parts, AnySac, Batch, Combine, Sac, SacConfig, StepPart, UpdateStats,
};

use crate::learn::nn::Layout;
use crate::sim::goals::GoalKind;

/// Body features at the start of the observation (grip point, fingers, their velocities).
pub const DIM_BODY: usize = crate::sim::world::BODY_OBS_LEN;
/// Features per block in the observation; the first 3 are its position.
pub const DIM_OBJ: usize = crate::sim::world::BLOCK_OBS_LEN;
/// Action size.
pub const DIM_ACT: usize = crate::sim::world::ACTION_LEN;

// The networks' parameter shapes, their PyTorch layouts and the committed reference update
// (`fixtures/reference/`) are those of a 10 + 15 n observation and a 4-D action: a world whose
// observation changes must fail to build until they are re-derived.
const _: () = assert!(
    DIM_BODY == 10 && DIM_OBJ == 15 && DIM_ACT == 4,
    "the world's observation or action layout changed: re-derive the network inputs"
);
/// Hidden width of every MLP.
pub const HIDDEN: usize = 256;

/// Which block values the edge network sees of its two blocks (docs/learning.md#width-settings).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EdgeFeatures {
    /// The block positions, 3 values each (the public refactor and the PyTorch peer).
    Positions,
    /// All 15 block features (the paper's semantic runs).
    All,
}

crate::named_enum!(EdgeFeatures, "edge features", {
    Positions => "positions",
    All => "all",
});

impl EdgeFeatures {
    /// Values per block on an edge: 3 or 15.
    pub fn per_block(&self) -> usize {
        match self {
            EdgeFeatures::Positions => 3,
            EdgeFeatures::All => DIM_OBJ,
        }
    }
}

/// IN's wiring (docs/learning.md#in).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum InWiring {
    /// The authors' code, the paper's: the actor has no edge stage of its own and reads the
    /// critic's (trained by the critic's loss alone), the target critic reads the online edge
    /// stage, and continuous edges carry both blocks' target-minus-achieved coordinates.
    Shared,
    /// An edge stage of the actor's own and the target critic's own copy; continuous edges
    /// carry block i's coordinates, as in the other graph networks.
    Separate,
}

crate::named_enum!(InWiring, "IN wiring", {
    Shared => "shared",
    Separate => "separate",
});

/// The input sizes and the width settings every network is built from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Dims {
    /// Blocks in the world (nodes of the graph).
    pub n_obj: usize,
    /// Semantic predicates or continuous target coordinates.
    pub goal_kind: GoalKind,
    /// What the edge network sees of each block.
    pub edge_features: EdgeFeatures,
    /// Output width of NN_node (GN, IN, DS) as a multiple of its input: 2 (the refactor and
    /// the PyTorch peer) or 3 (the paper's semantic runs).
    pub node_factor: usize,
    /// docs/learning.md#matched-capacity: RN stacks a second edge MLP, DS a second node MLP
    /// (the authors' experiment branches, so the paper's agents); off in the later refactor
    /// and the PyTorch peer. GN, IN and Flat have no such MLP.
    pub stacked_mlp: bool,
    /// Flat's hidden layers: 2 (every branch of the authors' code, the PyTorch peer) or 3.
    pub flat_hidden_layers: usize,
    /// IN's wiring: the actor borrowing the critic's edge stage (the authors' code), or an edge
    /// stage of its own (the PyTorch peer's conventions).
    pub in_wiring: InWiring,
}

impl Default for Dims {
    /// Five blocks, semantic goals, the PyTorch peer's widths.
    fn default() -> Self {
        Dims::semantic(5)
    }
}

impl Dims {
    /// `n_obj` blocks, semantic goals, positions on the edges, node width 2x, single MLPs, two
    /// hidden layers in Flat, IN with an edge stage of the actor's own.
    pub fn semantic(n_obj: usize) -> Dims {
        Dims {
            n_obj,
            goal_kind: GoalKind::Semantic,
            edge_features: EdgeFeatures::Positions,
            node_factor: 2,
            stacked_mlp: false,
            flat_hidden_layers: 2,
            in_wiring: InWiring::Separate,
        }
    }

    /// `n_obj` blocks, continuous goals (3 target coordinates per block).
    pub fn continuous(n_obj: usize) -> Dims {
        Dims {
            goal_kind: GoalKind::Continuous,
            ..Dims::semantic(n_obj)
        }
    }

    /// Observation size, 10 + 15 n (85 for 5 blocks).
    pub fn obs(&self) -> usize {
        DIM_BODY + DIM_OBJ * self.n_obj
    }

    /// Number of `close` entries, n (n - 1) / 2; they come first in a semantic goal.
    pub fn n_close(&self) -> usize {
        self.n_obj * (self.n_obj - 1) / 2
    }

    /// Directed edges (ordered pairs), n (n - 1); also the number of `above` entries.
    pub fn n_edges(&self) -> usize {
        self.n_obj * (self.n_obj - 1)
    }

    /// Goal size: semantic n (n - 1) / 2 + n (n - 1) (30 for 5 blocks), continuous 3 n.
    pub fn goal(&self) -> usize {
        match self.goal_kind {
            GoalKind::Semantic => self.n_close() + self.n_edges(),
            GoalKind::Continuous => 3 * self.n_obj,
        }
    }

    /// Goal values on each edge (i, j): semantic `[close{i,j}, above(i,j)]` (2), continuous
    /// block i's 3 coordinates.
    pub fn edge_goal(&self) -> usize {
        match self.goal_kind {
            GoalKind::Semantic => 2,
            GoalKind::Continuous => 3,
        }
    }

    /// Goal values of one block (deep sets): semantic 3 (n - 1), continuous 3.
    pub fn block_goal(&self) -> usize {
        match self.goal_kind {
            GoalKind::Semantic => 3 * (self.n_obj - 1),
            GoalKind::Continuous => 3,
        }
    }

    /// Goal indices of block i (deep sets), ascending.
    pub fn block_goal_entries(&self, i: usize) -> Vec<usize> {
        match self.goal_kind {
            GoalKind::Semantic => crate::sim::goals::GoalLayout {
                n_blocks: self.n_obj,
            }
            .block_entries(i),
            GoalKind::Continuous => (3 * i..3 * i + 3).collect(),
        }
    }
}

/// Which actor-critic.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Arch {
    Flat,
    Rn,
    Gn,
    /// Interaction network: GN without the globals in the edge input.
    In,
    /// Deep sets: node update only.
    Ds,
}

impl Arch {
    pub const ALL: [Arch; 5] = [Arch::Flat, Arch::Rn, Arch::Gn, Arch::In, Arch::Ds];
}

crate::named_enum!(Arch, "architecture", {
    Flat => "flat",
    Rn => "rn",
    Gn => "gn",
    In => "in",
    Ds => "ds",
}, any_case);

/// A batch of network inputs: observations (batch x obs), achieved and desired goals
/// (batch x goal). The networks see `g - ag`.
#[derive(Clone, Copy, Debug)]
pub struct GoalObs<'a> {
    pub obs: &'a [f32],
    pub ag: &'a [f32],
    pub g: &'a [f32],
    pub batch: usize,
}

/// A policy network: observation and goal to the mean and raw (unclamped) log-std of the
/// Gaussian before the tanh.
pub trait Actor {
    /// Activations of one forward pass, kept for the backward pass.
    type Tape: Default;
    fn layout(&self) -> &Layout;
    fn dims(&self) -> Dims;
    /// The forward pass on the actor's parameters `p`; `critic` holds the online critic's,
    /// which IN's shared wiring reads in [`Actor::shared_critic_params`] and every other actor
    /// ignores.
    fn forward(&self, p: &[f32], critic: &[f32], x: &GoalObs, tape: &mut Self::Tape);
    /// The critic's parameters this actor reads, and no gradient of its reaches: IN's shared
    /// wiring, the critic's edge stage. The target critic reads the online ones there too
    /// ([`Sac::step`]). Empty for every other actor.
    fn shared_critic_params(&self) -> std::ops::Range<usize> {
        0..0
    }
    /// (mean, raw log-std) of the last forward pass, batch x 4 each.
    fn head<'t>(&self, tape: &'t Self::Tape, batch: usize) -> (&'t [f32], &'t [f32]);
    /// Adds the parameter gradients of the last forward pass to `grad`, given the gradients of
    /// its outputs.
    fn backward(
        &self,
        p: &[f32],
        grad: &mut [f32],
        batch: usize,
        tape: &mut Self::Tape,
        d_mean: &[f32],
        d_log_std: &[f32],
    );
}

/// Twin Q networks in one module (they share parts in RN, GN, IN and DS).
pub trait Critic {
    type Tape: Default;
    fn layout(&self) -> &Layout;
    fn dims(&self) -> Dims;
    fn forward(&self, p: &[f32], x: &GoalObs, act: &[f32], tape: &mut Self::Tape);
    /// (q1, q2) of the last forward pass, batch values each.
    fn q<'t>(&self, tape: &'t Self::Tape, batch: usize) -> (&'t [f32], &'t [f32]);
    /// Backward of the last forward pass given dL/dq1 and dL/dq2: adds the parameter gradients
    /// to `grad` when given, and writes dL/d(action) (batch x 4) to `d_act` when given.
    #[allow(clippy::too_many_arguments)]
    fn backward(
        &self,
        p: &[f32],
        grad: Option<&mut [f32]>,
        batch: usize,
        tape: &mut Self::Tape,
        dq1: &[f32],
        dq2: &[f32],
        d_act: Option<&mut [f32]>,
    );
}

/// `Some(buf)` when `want`: an optional gradient output.
fn maybe(buf: &mut [f32], want: bool) -> Option<&mut [f32]> {
    if want {
        Some(buf)
    } else {
        None
    }
}

#[cfg(test)]
mod reference;
#[cfg(test)]
mod tests;
#[cfg(test)]
mod tests_in_ds;
#[cfg(test)]
mod tests_in_shared;
#[cfg(test)]
mod tests_options;
