//! Predicates, goals, rewards, evaluation classes and transfer held-out sets.
//!
//! Everything here is a pure function: block positions in, goal vectors, rewards and class
//! labels out. Nothing reads the world, a trace, a clock or an unseeded random source; the only
//! randomness comes from a caller-supplied [`Rng`].
//!
//! # Semantic goals
//!
//! A semantic goal over `n` blocks is a vector of `n (n - 1) / 2` *close* entries followed by
//! `n (n - 1)` *above* entries (30 values for 5 blocks), each exactly `+1.0` (true) or `-1.0`
//! (false):
//!
//! - close entries are indexed by unordered pairs in lexicographic order
//!   `(0,1), (0,2), ..., (n-2,n-1)` ([`GoalLayout::close_index`]);
//! - above entries follow, indexed by ordered pairs `a != b` in the order
//!   `(0,1), (0,2), ..., (1,0), (1,2), ...` ([`GoalLayout::above_index`]); entry `(a, b)` says
//!   "block `a` is directly above block `b`".
//!
//! Each block takes part in `3 (n - 1)` entries (12 for 5 blocks), its *per-object index set*
//! ([`GoalLayout::block_entries`]). A block is satisfied when all its entries match the goal,
//! and the semantic reward counts the satisfied blocks.
//!
//! # Continuous goals
//!
//! A continuous goal is the `3 n` target coordinates of the blocks, block `i` at entries
//! `3 i .. 3 i + 3`. A block is placed when its centre is strictly within [`PLACED_DIST_M`] of
//! its target, and the continuous reward counts the placed blocks. Target sampling lives in
//! [`sample_continuous_goal`] and [`stack_positions`].
//!
//! # Comparisons
//!
//! Entries are compared by sign: an achieved and a desired entry match when both are positive
//! or both are not. On proper `+1` / `-1` vectors this is plain equality. All geometry is `f32`;
//! distances are Euclidean norms computed with a correctly rounded square root, so every result
//! is bit-reproducible.

mod classes;
mod continuous;
mod transfer;

#[cfg(test)]
mod tests;

pub use classes::{classes_for, classify_semantic, enumerate_class, sample_class, SemanticClass};
pub use continuous::{
    air_targets_allowed, class_order, continuous_class_count, continuous_class_name,
    continuous_classes_for, lift_air_target, random_slots, sample_continuous_class,
    sample_continuous_class_with, sample_continuous_goal, sample_continuous_goal_with,
    sample_table_xy, stack_positions, stack_positions_with, table_positions,
    try_sample_continuous_goal, try_sample_continuous_goal_with, BaseDraw, AIR_TARGET_MAX_LIFT_M,
    BASE_CLEAR_ABOVE_BLOCKS, BASE_CLEAR_OF_START_XY_M, CONTINUOUS_CLASS_NAMES,
    MAX_CONTINUOUS_CLASS, MAX_PLACEMENT_TRIES, PLACEMENT_HALF_RANGE_M, RESET_MIN_XY_M,
    STACK_STEP_M, TARGET_MIN_XY_M,
};
pub use transfer::{
    has_pyramid_pattern, has_stack3_pattern, is_held_out, paper_test_classes,
    scenario_test_classes, TransferScenario,
};

use crate::sim::rng::Rng;
use crate::sim::world::BLOCK_REST_Z_M;
use std::sync::OnceLock;

/// Two blocks are close when the 3-D distance between their centres is strictly below this
/// (metres).
pub const CLOSE_DIST_M: f32 = 0.09;
/// "a above b" needs the horizontal (xy) distance between the centres strictly below this
/// (metres).
pub const ABOVE_XY_M: f32 = 0.05;
/// "a above b" needs `z_a - z_b` strictly above this (metres).
pub const ABOVE_DZ_MIN_M: f32 = 0.03;
/// "a above b" needs `z_a - z_b` strictly below this (metres); a block two levels up
/// (about 0.10 m) is therefore not above.
pub const ABOVE_DZ_MAX_M: f32 = 0.06;
/// A block is placed on its continuous target when the 3-D distance is strictly below this
/// (metres).
pub const PLACED_DIST_M: f32 = 0.05;
/// Half the edge of a block (metres): blocks are 5 cm cubes.
pub const BLOCK_HALF_M: f32 = 0.025;
/// The z of a block's centre when it rests on the table (metres), the "height offset".
pub const TABLE_BLOCK_Z_M: f32 = 0.425;
/// The smallest number of blocks a layout supports. One block has no semantic entries (they
/// relate pairs): it serves continuous goals only, a push task like Fetch's Push.
pub const MIN_BLOCKS: usize = 1;
/// The largest number of blocks a layout supports.
pub const MAX_BLOCKS: usize = 6;

/// The value of a true semantic entry.
pub const ENTRY_TRUE: f32 = 1.0;
/// The value of a false semantic entry.
pub const ENTRY_FALSE: f32 = -1.0;

/// Errors from goal construction and validation. Each variant carries the values that failed.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum GoalError {
    /// The number of blocks is not supported.
    #[error("number of blocks {n_blocks} is outside 1..=6")]
    BlockCount {
        /// The rejected number of blocks.
        n_blocks: usize,
    },
    /// A goal vector has the wrong number of entries for its kind and layout.
    #[error("{kind} goal has {found} entries, expected {expected}")]
    GoalLength {
        /// The goal kind the vector was checked against.
        kind: GoalKind,
        /// The length the layout needs.
        expected: usize,
        /// The length that was given.
        found: usize,
    },
    /// A list of block positions has the wrong length.
    #[error("got {found} block positions, expected {expected}")]
    PositionCount {
        /// The number of blocks in the layout.
        expected: usize,
        /// The number of positions given.
        found: usize,
    },
    /// A semantic goal entry is not exactly +1 or -1.
    #[error("semantic goal entry {index} is {value}, expected +1 or -1")]
    EntryValue {
        /// The entry's index.
        index: usize,
        /// The offending value.
        value: f32,
    },
    /// A continuous goal entry is not finite.
    #[error("continuous goal entry {index} is {value}, expected a finite coordinate")]
    NonFinite {
        /// The entry's index.
        index: usize,
        /// The offending value.
        value: f32,
    },
    /// A goal kind name was not recognised.
    #[error("unknown goal kind {name:?} (expected \"semantic\" or \"continuous\")")]
    UnknownKind {
        /// The rejected name.
        name: String,
    },
    /// A semantic class name was not recognised.
    #[error("unknown semantic class {name:?}")]
    UnknownClass {
        /// The rejected name.
        name: String,
    },
    /// A transfer scenario name was not recognised.
    #[error(
        "unknown transfer scenario {name:?} (expected none, combinations or pyramids-and-stacks)"
    )]
    UnknownScenario {
        /// The rejected name.
        name: String,
    },
    /// A continuous goal class is out of range for the layout.
    #[error("continuous class {class_k} is outside 0..={max} for {n_blocks} blocks")]
    ContinuousClass {
        /// The rejected class.
        class_k: usize,
        /// The largest class the layout allows.
        max: usize,
        /// The number of blocks.
        n_blocks: usize,
    },
    /// A stack height is out of range for the layout.
    #[error("stack height {height} is outside 1..={n_blocks}")]
    StackHeight {
        /// The rejected height.
        height: usize,
        /// The number of blocks.
        n_blocks: usize,
    },
    /// A block-to-slot assignment is not a permutation of the blocks.
    #[error("slot assignment {slots:?} is not a permutation of 0..{n_blocks}")]
    SlotAssignment {
        /// The rejected assignment.
        slots: Vec<usize>,
        /// The number of blocks.
        n_blocks: usize,
    },
}

/// The two goal spaces.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GoalKind {
    /// Binary close / above predicates (`+1` / `-1` entries).
    Semantic,
    /// Target coordinates, three per block.
    Continuous,
}

impl GoalKind {
    /// Both kinds, semantic first.
    pub const ALL: [GoalKind; 2] = [GoalKind::Semantic, GoalKind::Continuous];
}

crate::named_enum!(GoalKind, "goal kind", {
    Semantic => "semantic",
    Continuous => "continuous",
}, error: GoalError = |s| GoalError::UnknownKind { name: s.to_string() });

/// The shape of the goal vectors for a given number of blocks.
///
/// Construct it with [`GoalLayout::new`], which checks `1 <= n_blocks <= 6`. The index
/// functions panic on block indices outside `0..n_blocks` and on `a == b`, since those are
/// programming errors, never data errors.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GoalLayout {
    /// Number of blocks, in `1..=6`.
    pub n_blocks: usize,
}

/// Per-block semantic index sets, computed once per block count.
static BLOCK_ENTRIES: [OnceLock<Vec<Vec<usize>>>; MAX_BLOCKS - MIN_BLOCKS + 1] =
    [const { OnceLock::new() }; MAX_BLOCKS - MIN_BLOCKS + 1];

impl GoalLayout {
    /// A layout for `n_blocks` blocks; [`GoalError::BlockCount`] outside `1..=6`.
    pub fn new(n_blocks: usize) -> Result<Self, GoalError> {
        if (MIN_BLOCKS..=MAX_BLOCKS).contains(&n_blocks) {
            Ok(GoalLayout { n_blocks })
        } else {
            Err(GoalError::BlockCount { n_blocks })
        }
    }

    /// Number of close entries, `n (n - 1) / 2` (10 for 5 blocks).
    pub fn n_close(&self) -> usize {
        self.n_blocks * (self.n_blocks - 1) / 2
    }

    /// Number of above entries, `n (n - 1)` (20 for 5 blocks).
    pub fn n_above(&self) -> usize {
        self.n_blocks * (self.n_blocks - 1)
    }

    /// Length of a semantic goal, `n_close + n_above` (30 for 5 blocks).
    pub fn semantic_len(&self) -> usize {
        self.n_close() + self.n_above()
    }

    /// Length of a continuous goal, `3 n` (15 for 5 blocks).
    pub fn continuous_len(&self) -> usize {
        3 * self.n_blocks
    }

    /// Length of a goal of the given kind.
    pub fn goal_len(&self, kind: GoalKind) -> usize {
        match kind {
            GoalKind::Semantic => self.semantic_len(),
            GoalKind::Continuous => self.continuous_len(),
        }
    }

    /// Number of entries in one block's semantic index set, `3 (n - 1)` (12 for 5 blocks).
    pub fn block_entry_count(&self) -> usize {
        3 * (self.n_blocks - 1)
    }

    fn check_pair(&self, a: usize, b: usize) {
        assert!(
            a < self.n_blocks && b < self.n_blocks && a != b,
            "block pair ({a}, {b}) is invalid for {} blocks",
            self.n_blocks
        );
    }

    /// Index of the close entry of blocks `a` and `b` (symmetric: `close_index(a, b) ==
    /// close_index(b, a)`), in `0..n_close`, lexicographic pair order.
    ///
    /// Panics if `a == b` or either is out of range.
    pub fn close_index(&self, a: usize, b: usize) -> usize {
        self.check_pair(a, b);
        let (lo, hi) = if a < b { (a, b) } else { (b, a) };
        lo * (2 * self.n_blocks - lo - 1) / 2 + (hi - lo - 1)
    }

    /// Index of the above entry "block `a` directly above block `b`", in
    /// `n_close..semantic_len`, ordered-pair order `(0,1), (0,2), ..., (1,0), (1,2), ...`.
    ///
    /// Panics if `a == b` or either is out of range.
    pub fn above_index(&self, a: usize, b: usize) -> usize {
        self.check_pair(a, b);
        let col = if b < a { b } else { b - 1 };
        self.n_close() + a * (self.n_blocks - 1) + col
    }

    /// The pair `(a, b)` with `a < b` of close entry `index` (inverse of [`Self::close_index`]).
    ///
    /// Panics if `index >= n_close`.
    pub fn close_pair(&self, index: usize) -> (usize, usize) {
        assert!(index < self.n_close(), "close entry {index} out of range");
        let mut rest = index;
        for a in 0..self.n_blocks {
            let row = self.n_blocks - a - 1;
            if rest < row {
                return (a, a + 1 + rest);
            }
            rest -= row;
        }
        unreachable!("close entry {index} out of range")
    }

    /// The ordered pair `(a, b)` of above entry `index` (an index into the whole semantic
    /// goal, so `n_close <= index < semantic_len`; inverse of [`Self::above_index`]).
    ///
    /// Panics if `index` is not an above entry.
    pub fn above_pair(&self, index: usize) -> (usize, usize) {
        assert!(
            (self.n_close()..self.semantic_len()).contains(&index),
            "above entry {index} out of range"
        );
        let k = index - self.n_close();
        let a = k / (self.n_blocks - 1);
        let col = k % (self.n_blocks - 1);
        let b = if col < a { col } else { col + 1 };
        (a, b)
    }

    /// The semantic entries relating blocks `i` and `j` as seen from edge `(i, j)` of the
    /// graph networks: `[close_index(i, j), above_index(i, j)]`.
    pub fn edge_entries(&self, i: usize, j: usize) -> [usize; 2] {
        [self.close_index(i, j), self.above_index(i, j)]
    }

    fn compute_block_entries(&self, i: usize) -> Vec<usize> {
        let n = self.n_blocks;
        let mut out = Vec::with_capacity(self.block_entry_count());
        // Close entries: rows of the lower blocks, then block i's own row.
        out.extend((0..i).map(|j| self.close_index(j, i)));
        out.extend((i + 1..n).map(|j| self.close_index(i, j)));
        // Above entries: "j above i" for lower j, then block i's own row, then higher j.
        out.extend((0..i).map(|j| self.above_index(j, i)));
        out.extend((0..n).filter(|&j| j != i).map(|j| self.above_index(i, j)));
        out.extend((i + 1..n).map(|j| self.above_index(j, i)));
        debug_assert!(out.windows(2).all(|w| w[0] < w[1]));
        out
    }

    fn entries_table(&self) -> &'static [Vec<usize>] {
        assert!(
            (MIN_BLOCKS..=MAX_BLOCKS).contains(&self.n_blocks),
            "number of blocks {} is outside 1..=6",
            self.n_blocks
        );
        BLOCK_ENTRIES[self.n_blocks - MIN_BLOCKS].get_or_init(|| {
            (0..self.n_blocks)
                .map(|i| self.compute_block_entries(i))
                .collect()
        })
    }

    /// The per-object index set of block `i`: its close entries and the above entries in both
    /// directions that involve it, sorted ascending (12 entries for 5 blocks: 4 close and 8
    /// above). Allocates a copy; see [`Self::block_entries_ref`] for hot loops.
    pub fn block_entries(&self, i: usize) -> Vec<usize> {
        self.block_entries_ref(i).to_vec()
    }

    /// Like [`Self::block_entries`] but borrowed from a table computed once per block count:
    /// no allocation, suitable for inner loops.
    ///
    /// Panics if `i >= n_blocks`.
    pub fn block_entries_ref(&self, i: usize) -> &'static [usize] {
        assert!(i < self.n_blocks, "block {i} out of range");
        &self.entries_table()[i]
    }

    /// Every block's index set, block 0 first.
    pub fn block_entries_all(&self) -> Vec<Vec<usize>> {
        self.entries_table().to_vec()
    }

    /// The continuous entries of block `i`: `[3 i, 3 i + 1, 3 i + 2]` (its x, y, z).
    ///
    /// Panics if `i >= n_blocks`.
    pub fn continuous_entries(&self, i: usize) -> [usize; 3] {
        assert!(i < self.n_blocks, "block {i} out of range");
        [3 * i, 3 * i + 1, 3 * i + 2]
    }

    /// The entries of block `i` for either goal kind (semantic index set or coordinates).
    pub fn entries(&self, kind: GoalKind, i: usize) -> Vec<usize> {
        match kind {
            GoalKind::Semantic => self.block_entries(i),
            GoalKind::Continuous => self.continuous_entries(i).to_vec(),
        }
    }
}

fn distance3(a: [f32; 3], b: [f32; 3]) -> f32 {
    let (dx, dy, dz) = (a[0] - b[0], a[1] - b[1], a[2] - b[2]);
    (dx * dx + dy * dy + dz * dz).sqrt()
}

fn distance_xy(a: [f32; 3], b: [f32; 3]) -> f32 {
    let (dx, dy) = (a[0] - b[0], a[1] - b[1]);
    (dx * dx + dy * dy).sqrt()
}

fn truth(value: bool) -> f32 {
    if value {
        ENTRY_TRUE
    } else {
        ENTRY_FALSE
    }
}

fn entries_match(achieved: f32, desired: f32) -> bool {
    (achieved > 0.0) == (desired > 0.0)
}

/// The close predicate: the 3-D distance between the two block centres is `< 0.09` m.
/// Symmetric.
pub fn close(a: [f32; 3], b: [f32; 3]) -> bool {
    distance3(a, b) < CLOSE_DIST_M
}

/// The above predicate, "block `a` directly above block `b`": the xy distance is `< 0.05` m
/// and `0.03 < z_a - z_b < 0.06` (all strict). At most one of `above(a, b)` and `above(b, a)`
/// holds.
pub fn above(a: [f32; 3], b: [f32; 3]) -> bool {
    let dz = a[2] - b[2];
    distance_xy(a, b) < ABOVE_XY_M && dz > ABOVE_DZ_MIN_M && dz < ABOVE_DZ_MAX_M
}

/// How far above its resting height on the table a block's centre must be, with no block under
/// it, to count as lifted (m). A cube tipped onto an edge while pushed rises about 1 cm.
pub const LIFTED_ABOVE_REST_M: f32 = 0.02;

/// What one state does with the blocks: the experience hindsight relabelling can turn into
/// goals (a stack goal can only be relabelled from a state with a block on another).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LiftedStacked {
    /// Some block's centre is [`LIFTED_ABOVE_REST_M`] or more above its resting height on the
    /// table, with no block under it.
    pub lifted: bool,
    /// Some block is directly on another (the [`above`] predicate).
    pub stacked: bool,
}

/// [`LiftedStacked`] of the block centres `positions` (one per block).
pub fn lifted_stacked(positions: &[[f32; 3]]) -> LiftedStacked {
    let b = positions;
    let on = |i: usize| (0..b.len()).any(|j| j != i && above(b[i], b[j]));
    LiftedStacked {
        lifted: (0..b.len()).any(|i| b[i][2] >= BLOCK_REST_Z_M + LIFTED_ABOVE_REST_M && !on(i)),
        stacked: (0..b.len()).any(on),
    }
}

/// The semantic configuration of block centres `positions` (one per block), as a new vector.
///
/// Panics if `positions.len() != layout.n_blocks`.
pub fn semantic_achieved(layout: GoalLayout, positions: &[[f32; 3]]) -> Vec<f32> {
    let mut out = vec![ENTRY_FALSE; layout.semantic_len()];
    semantic_achieved_into(layout, positions, &mut out);
    out
}

/// [`semantic_achieved`] writing into `out` (every entry is overwritten).
///
/// Panics if `positions.len() != layout.n_blocks` or `out.len() != layout.semantic_len()`.
pub fn semantic_achieved_into(layout: GoalLayout, positions: &[[f32; 3]], out: &mut [f32]) {
    let n = layout.n_blocks;
    assert_eq!(positions.len(), n, "one position per block");
    assert_eq!(out.len(), layout.semantic_len(), "semantic goal length");
    for a in 0..n {
        for b in a + 1..n {
            let (pa, pb) = (positions[a], positions[b]);
            out[layout.close_index(a, b)] = truth(close(pa, pb));
            out[layout.above_index(a, b)] = truth(above(pa, pb));
            out[layout.above_index(b, a)] = truth(above(pb, pa));
        }
    }
}

/// Whether every entry of block `block`'s index set matches between `achieved` and `desired`.
///
/// Panics on lengths other than `layout.semantic_len()` or a block out of range.
pub fn semantic_block_satisfied(
    layout: GoalLayout,
    achieved: &[f32],
    desired: &[f32],
    block: usize,
) -> bool {
    check_len(layout.semantic_len(), achieved, desired);
    layout
        .block_entries_ref(block)
        .iter()
        .all(|&e| entries_match(achieved[e], desired[e]))
}

/// The semantic reward: the number of blocks all of whose entries match, `0..=n`, as `f32`.
///
/// Panics on lengths other than `layout.semantic_len()`.
pub fn semantic_reward(layout: GoalLayout, achieved: &[f32], desired: &[f32]) -> f32 {
    (0..layout.n_blocks)
        .filter(|&i| semantic_block_satisfied(layout, achieved, desired, i))
        .count() as f32
}

/// The continuous achieved goal: the block centres flattened to `3 n` values
/// `[x0, y0, z0, x1, ...]`.
pub fn continuous_achieved(positions: &[[f32; 3]]) -> Vec<f32> {
    positions.iter().flat_map(|p| p.iter().copied()).collect()
}

/// Whether block `block` is placed: its achieved coordinates are strictly within
/// [`PLACED_DIST_M`] (3-D) of its target.
///
/// Panics on lengths other than `layout.continuous_len()` or a block out of range.
pub fn continuous_block_placed(
    layout: GoalLayout,
    achieved: &[f32],
    desired: &[f32],
    block: usize,
) -> bool {
    check_len(layout.continuous_len(), achieved, desired);
    let [x, y, z] = layout.continuous_entries(block);
    let a = [achieved[x], achieved[y], achieved[z]];
    let d = [desired[x], desired[y], desired[z]];
    distance3(a, d) < PLACED_DIST_M
}

/// The continuous reward: the number of placed blocks, `0..=n`, as `f32`.
///
/// Panics on lengths other than `layout.continuous_len()`.
pub fn continuous_reward(layout: GoalLayout, achieved: &[f32], desired: &[f32]) -> f32 {
    (0..layout.n_blocks)
        .filter(|&i| continuous_block_placed(layout, achieved, desired, i))
        .count() as f32
}

/// Per block, whether it is satisfied (semantic) or placed (continuous).
pub fn blocks_satisfied(
    kind: GoalKind,
    layout: GoalLayout,
    achieved: &[f32],
    desired: &[f32],
) -> Vec<bool> {
    (0..layout.n_blocks)
        .map(|i| match kind {
            GoalKind::Semantic => semantic_block_satisfied(layout, achieved, desired, i),
            GoalKind::Continuous => continuous_block_placed(layout, achieved, desired, i),
        })
        .collect()
}

/// The reward of either kind: the number of satisfied blocks, `0..=n`.
pub fn reward(kind: GoalKind, layout: GoalLayout, achieved: &[f32], desired: &[f32]) -> f32 {
    match kind {
        GoalKind::Semantic => semantic_reward(layout, achieved, desired),
        GoalKind::Continuous => continuous_reward(layout, achieved, desired),
    }
}

/// Success: all `n` blocks are satisfied (every semantic entry matches, or every block is
/// placed).
pub fn success(kind: GoalKind, layout: GoalLayout, achieved: &[f32], desired: &[f32]) -> bool {
    match kind {
        GoalKind::Semantic => {
            (0..layout.n_blocks).all(|i| semantic_block_satisfied(layout, achieved, desired, i))
        }
        GoalKind::Continuous => {
            (0..layout.n_blocks).all(|i| continuous_block_placed(layout, achieved, desired, i))
        }
    }
}

fn check_len(expected: usize, achieved: &[f32], desired: &[f32]) {
    assert_eq!(achieved.len(), expected, "achieved goal length");
    assert_eq!(desired.len(), expected, "desired goal length");
}

/// Copies block `block`'s entries (its semantic index set, or its three coordinates) from
/// `source` into `target`: the per-block relabelling step of multi-criteria HER.
///
/// Panics on lengths other than the kind's goal length or a block out of range.
pub fn copy_block_entries(
    kind: GoalKind,
    layout: GoalLayout,
    block: usize,
    source: &[f32],
    target: &mut [f32],
) {
    let len = layout.goal_len(kind);
    assert_eq!(source.len(), len, "source goal length");
    assert_eq!(target.len(), len, "target goal length");
    match kind {
        GoalKind::Semantic => {
            for &e in layout.block_entries_ref(block) {
                target[e] = source[e];
            }
        }
        GoalKind::Continuous => {
            for e in layout.continuous_entries(block) {
                target[e] = source[e];
            }
        }
    }
}

/// Checks a goal's length and values: semantic entries must be exactly `+1` or `-1`,
/// continuous entries finite.
pub fn validate_goal(kind: GoalKind, layout: GoalLayout, goal: &[f32]) -> Result<(), GoalError> {
    let expected = layout.goal_len(kind);
    if goal.len() != expected {
        return Err(GoalError::GoalLength {
            kind,
            expected,
            found: goal.len(),
        });
    }
    for (index, &value) in goal.iter().enumerate() {
        match kind {
            GoalKind::Semantic if value != ENTRY_TRUE && value != ENTRY_FALSE => {
                return Err(GoalError::EntryValue { index, value });
            }
            GoalKind::Continuous if !value.is_finite() => {
                return Err(GoalError::NonFinite { index, value });
            }
            _ => {}
        }
    }
    Ok(())
}

/// Checks that there is one position per block.
pub fn validate_positions(layout: GoalLayout, positions: &[[f32; 3]]) -> Result<(), GoalError> {
    if positions.len() == layout.n_blocks {
        Ok(())
    } else {
        Err(GoalError::PositionCount {
            expected: layout.n_blocks,
            found: positions.len(),
        })
    }
}

/// A uniformly random `+1` / `-1` semantic vector (the goal used before any configuration has
/// been discovered). Draws one `rng.below(2)` per entry, in entry order.
pub fn random_semantic_goal(layout: GoalLayout, rng: &mut Rng) -> Vec<f32> {
    (0..layout.semantic_len())
        .map(|_| truth(rng.below(2) == 1))
        .collect()
}

/// A semantic vector as a bit mask: bit `e` is set when entry `e` is positive. Semantic goals
/// have at most 45 entries, so they fit.
pub(crate) fn goal_mask(goal: &[f32]) -> u64 {
    debug_assert!(goal.len() <= 64);
    goal.iter()
        .enumerate()
        .filter(|(_, &v)| v > 0.0)
        .fold(0u64, |m, (e, _)| m | (1u64 << e))
}

/// The inverse of [`goal_mask`] for a layout's semantic length.
pub(crate) fn mask_goal(layout: GoalLayout, mask: u64) -> Vec<f32> {
    (0..layout.semantic_len())
        .map(|e| truth(mask & (1u64 << e) != 0))
        .collect()
}
