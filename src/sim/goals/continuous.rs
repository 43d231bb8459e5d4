//! Continuous goal targets and exact stack placements (docs/goals.md#continuous-goals and
//! docs/world.md#stacked-reset).
//!
//! One placement routine, [`stack_positions`], serves three uses: continuous goal targets
//! (a stack of `k + 1` with the identity assignment and 0.06 m table spacing), the world's
//! biased reset (a stack of 2..5 with a random assignment) and the plain table reset (height 1).

use super::{GoalError, GoalKind, GoalLayout, BLOCK_HALF_M, TABLE_BLOCK_Z_M};
use crate::sim::rng::Rng;

/// Half-width of the square around the gripper start xy in which bases and table blocks are
/// drawn: offsets are `U(-0.15, 0.15)` in x and in y (metres).
pub const PLACEMENT_HALF_RANGE_M: f32 = 0.15;
/// Vertical spacing of consecutive blocks in an exact stack, one block edge (metres).
pub const STACK_STEP_M: f32 = 2.0 * BLOCK_HALF_M;
/// Smallest xy distance between a continuous goal's table target and every earlier target
/// (metres).
pub const TARGET_MIN_XY_M: f32 = 0.06;
/// Smallest xy distance between blocks of a table reset, `sqrt(2) * 0.05` (metres): two cubes
/// this far apart cannot overlap whatever their yaw.
pub const RESET_MIN_XY_M: f32 = std::f32::consts::SQRT_2 * 2.0 * BLOCK_HALF_M;
/// How many candidate positions [`sample_table_xy`] draws before it gives up and returns the
/// best one it saw.
pub const MAX_PLACEMENT_TRIES: usize = 1000;
/// With more than [`BASE_CLEAR_ABOVE_BLOCKS`] blocks and [`BaseDraw::ClearOfStart`], block
/// 0's target (the base) is redrawn while it is within this xy distance of the gripper start,
/// as the original does (metres).
pub const BASE_CLEAR_OF_START_XY_M: f32 = 0.09;
/// The rule of [`BASE_CLEAR_OF_START_XY_M`] applies with more than this many blocks.
pub const BASE_CLEAR_ABOVE_BLOCKS: usize = 4;
/// The largest continuous goal class (a stack of 5).
pub const MAX_CONTINUOUS_CLASS: usize = 4;
/// Names of the continuous classes `k = 0..=4`: no stack, then stacks of `k + 1`.
pub const CONTINUOUS_CLASS_NAMES: [&str; MAX_CONTINUOUS_CLASS + 1] =
    ["no stack", "S~2", "S~3", "S~4", "S~5"];

/// Number of continuous classes for a layout: `min(n, 5)` (class `k` needs `k + 1` blocks).
pub fn continuous_class_count(layout: GoalLayout) -> usize {
    layout.n_blocks.min(MAX_CONTINUOUS_CLASS + 1)
}

/// The continuous classes `0..continuous_class_count` for `n_blocks` blocks.
pub fn continuous_classes_for(n_blocks: usize) -> Vec<usize> {
    (0..n_blocks.min(MAX_CONTINUOUS_CLASS + 1)).collect()
}

/// The name of continuous class `k` ([`CONTINUOUS_CLASS_NAMES`]), `None` past class 4.
pub fn continuous_class_name(k: usize) -> Option<&'static str> {
    CONTINUOUS_CLASS_NAMES.get(k).copied()
}

/// Where a class name sorts in tables: the semantic classes in the paper's order, then the
/// continuous ones, then any other name (alphabetically, by the caller's tie-break).
pub fn class_order(name: &str) -> usize {
    if let Some(c) = super::SemanticClass::from_name(name) {
        return c.index();
    }
    match CONTINUOUS_CLASS_NAMES.iter().position(|&n| n == name) {
        Some(k) => 100 + k,
        None => 1000,
    }
}

fn xy_distance(a: [f32; 2], b: [f32; 2]) -> f32 {
    let (dx, dy) = (a[0] - b[0], a[1] - b[1]);
    (dx * dx + dy * dy).sqrt()
}

fn draw_xy(rng: &mut Rng, base_xy: [f32; 2]) -> [f32; 2] {
    let x = base_xy[0] + rng.range_f32(-PLACEMENT_HALF_RANGE_M, PLACEMENT_HALF_RANGE_M);
    let y = base_xy[1] + rng.range_f32(-PLACEMENT_HALF_RANGE_M, PLACEMENT_HALF_RANGE_M);
    [x, y]
}

/// Where a continuous goal's base (block 0's target) may fall.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BaseDraw {
    /// Anywhere in the placement square: one draw.
    Anywhere,
    /// As the original: with more than [`BASE_CLEAR_ABOVE_BLOCKS`] blocks the base is redrawn
    /// while within [`BASE_CLEAR_OF_START_XY_M`] (xy) of the gripper start; with fewer blocks
    /// it is [`BaseDraw::Anywhere`] (the same single draw).
    ClearOfStart,
}

impl BaseDraw {
    /// The rule a training run uses: [`BaseDraw::ClearOfStart`] when `clear_of_start` (the
    /// paper's), else [`BaseDraw::Anywhere`].
    pub fn from_setting(clear_of_start: bool) -> BaseDraw {
        if clear_of_start {
            BaseDraw::ClearOfStart
        } else {
            BaseDraw::Anywhere
        }
    }

    /// Whether the redraw applies with `n_blocks` blocks.
    pub fn redraws(self, n_blocks: usize) -> bool {
        self == BaseDraw::ClearOfStart && n_blocks > BASE_CLEAR_ABOVE_BLOCKS
    }
}

/// The base of a stack: [`draw_xy`] once, or (when `redraw`) drawn again while within
/// [`BASE_CLEAR_OF_START_XY_M`] of `base_xy`, at most [`MAX_PLACEMENT_TRIES`] times (then the
/// farthest candidate seen, the first on ties; the clear area is most of the square, so that
/// fallback is never needed in practice).
fn draw_base(rng: &mut Rng, base_xy: [f32; 2], redraw: bool) -> [f32; 2] {
    if !redraw {
        return draw_xy(rng, base_xy);
    }
    let mut best = None::<([f32; 2], f32)>;
    for _ in 0..MAX_PLACEMENT_TRIES {
        let candidate = draw_xy(rng, base_xy);
        let d = xy_distance(candidate, base_xy);
        if d >= BASE_CLEAR_OF_START_XY_M {
            return candidate;
        }
        if best.is_none_or(|(_, b)| d > b) {
            best = Some((candidate, d));
        }
    }
    best.map(|(p, _)| p).unwrap_or(base_xy)
}

/// A table position `base_xy + U(-0.15, 0.15)^2` at least `min_dist` (xy) from every point of
/// `earlier`.
///
/// Each try draws x then y. A candidate is accepted when its distance to every earlier point is
/// `>= min_dist`. After [`MAX_PLACEMENT_TRIES`] rejected tries the candidate with the largest
/// smallest distance seen so far is returned (the first such on ties), so the call always ends;
/// with the reference sizes (at most 6 blocks in a 0.3 m square) the fallback is never needed
/// in practice.
pub fn sample_table_xy(
    rng: &mut Rng,
    base_xy: [f32; 2],
    earlier: &[[f32; 2]],
    min_dist: f32,
) -> [f32; 2] {
    let mut best = None::<([f32; 2], f32)>;
    for _ in 0..MAX_PLACEMENT_TRIES {
        let candidate = draw_xy(rng, base_xy);
        let nearest = earlier
            .iter()
            .map(|&p| xy_distance(candidate, p))
            .fold(f32::INFINITY, f32::min);
        if nearest >= min_dist {
            return candidate;
        }
        if best.is_none_or(|(_, d)| nearest > d) {
            best = Some((candidate, nearest));
        }
    }
    best.map(|(p, _)| p).unwrap_or(base_xy)
}

/// Block positions (indexed by block) for an exact stack of `height` blocks plus table blocks.
///
/// `slots` is a permutation of `0..n`: slot `s` holds block `slots[s]`. Slots `0..height`
/// form the stack, slot 0 at the bottom: its xy is `base_xy + U(-0.15, 0.15)^2` (x drawn
/// first, then y) and slot `s` sits at z = `0.425 + 0.05 s` on the same xy. The remaining
/// slots, in slot order, get table positions at z = 0.425 from [`sample_table_xy`], at least
/// `min_table_dist` (xy) from the stack and from every earlier table block.
///
/// Height 1 is a plain table placement (no stack). Errors: [`GoalError::StackHeight`] outside
/// `1..=n`, [`GoalError::SlotAssignment`] when `slots` is not a permutation.
pub fn stack_positions(
    layout: GoalLayout,
    height: usize,
    slots: &[usize],
    base_xy: [f32; 2],
    min_table_dist: f32,
    rng: &mut Rng,
) -> Result<Vec<[f32; 3]>, GoalError> {
    stack_positions_with(
        layout,
        height,
        slots,
        base_xy,
        min_table_dist,
        BaseDraw::Anywhere,
        rng,
    )
}

/// [`stack_positions`] with the base drawn by `base_draw` (slot 0's xy; with
/// [`BaseDraw::ClearOfStart`] and more than 4 blocks it is kept at least 0.09 m from
/// `base_xy`, the gripper start).
pub fn stack_positions_with(
    layout: GoalLayout,
    height: usize,
    slots: &[usize],
    base_xy: [f32; 2],
    min_table_dist: f32,
    base_draw: BaseDraw,
    rng: &mut Rng,
) -> Result<Vec<[f32; 3]>, GoalError> {
    let n = layout.n_blocks;
    if !(1..=n).contains(&height) {
        return Err(GoalError::StackHeight {
            height,
            n_blocks: n,
        });
    }
    let mut seen = vec![false; n];
    let is_permutation = slots.len() == n
        && slots
            .iter()
            .all(|&b| b < n && !std::mem::replace(&mut seen[b], true));
    if !is_permutation {
        return Err(GoalError::SlotAssignment {
            slots: slots.to_vec(),
            n_blocks: n,
        });
    }
    let mut positions = vec![[0.0f32; 3]; n];
    let base = draw_base(rng, base_xy, base_draw.redraws(n));
    for (s, &block) in slots[..height].iter().enumerate() {
        positions[block] = [base[0], base[1], TABLE_BLOCK_Z_M + STACK_STEP_M * s as f32];
    }
    let mut earlier = vec![base];
    for &block in &slots[height..] {
        let xy = sample_table_xy(rng, base_xy, &earlier, min_table_dist);
        positions[block] = [xy[0], xy[1], TABLE_BLOCK_Z_M];
        earlier.push(xy);
    }
    Ok(positions)
}

/// A table placement of every block (the unbiased reset): [`stack_positions`] with height 1
/// and the identity assignment, so block 0 is drawn first.
pub fn table_positions(
    layout: GoalLayout,
    base_xy: [f32; 2],
    min_dist: f32,
    rng: &mut Rng,
) -> Vec<[f32; 3]> {
    let slots: Vec<usize> = (0..layout.n_blocks).collect();
    stack_positions(layout, 1, &slots, base_xy, min_dist, rng)
        .expect("height 1 and the identity are always valid")
}

/// A uniformly random block-to-slot assignment for [`stack_positions`]: the identity shuffled
/// with [`Rng::shuffle`].
pub fn random_slots(layout: GoalLayout, rng: &mut Rng) -> Vec<usize> {
    let mut slots: Vec<usize> = (0..layout.n_blocks).collect();
    rng.shuffle(&mut slots);
    slots
}

/// Largest lift of an air target above its table height (m): FetchPickAndPlace draws up to
/// 0.45 m; here the hand's workspace ends 0.325 m above a resting block's centre, and 0.2 m
/// keeps every target within reach and no higher than the top of a stack of 5.
pub const AIR_TARGET_MAX_LIFT_M: f32 = 0.2;

/// Whether air targets can be drawn for goals of `kind` over `n_blocks` blocks: continuous
/// goals on one block only (the training configuration and the report's baseline both ask).
pub fn air_targets_allowed(kind: GoalKind, n_blocks: usize) -> bool {
    kind == GoalKind::Continuous && n_blocks == 1
}

/// FetchPickAndPlace's air targets for a one-block continuous goal (`goal` = its 3
/// coordinates): with probability `air_target_p` the target is raised by
/// `U(0, AIR_TARGET_MAX_LIFT_M)`, its xy kept. At `air_target_p == 0` nothing is drawn from
/// `rng`, so runs without the setting keep their draws (docs/departures.md#air-targets).
///
/// Panics when `air_target_p > 0` and `goal` is not one block's 3 coordinates (the training
/// configuration allows the setting only with one block).
pub fn lift_air_target(goal: &mut [f32], air_target_p: f64, rng: &mut Rng) {
    if air_target_p > 0.0 {
        assert_eq!(goal.len(), 3, "air targets are for one-block goals");
        if rng.bernoulli(air_target_p) {
            goal[2] += rng.range_f32(0.0, AIR_TARGET_MAX_LIFT_M);
        }
    }
}

/// [`sample_continuous_goal`] with the class checked: [`GoalError::ContinuousClass`] unless
/// `class_k < continuous_class_count(layout)`.
pub fn try_sample_continuous_goal(
    layout: GoalLayout,
    class_k: usize,
    base_xy: [f32; 2],
    rng: &mut Rng,
) -> Result<Vec<f32>, GoalError> {
    try_sample_continuous_goal_with(layout, class_k, base_xy, BaseDraw::Anywhere, rng)
}

/// [`try_sample_continuous_goal`] with the base drawn by `base_draw`.
pub fn try_sample_continuous_goal_with(
    layout: GoalLayout,
    class_k: usize,
    base_xy: [f32; 2],
    base_draw: BaseDraw,
    rng: &mut Rng,
) -> Result<Vec<f32>, GoalError> {
    let count = continuous_class_count(layout);
    if class_k >= count {
        return Err(GoalError::ContinuousClass {
            class_k,
            max: count - 1,
            n_blocks: layout.n_blocks,
        });
    }
    let slots: Vec<usize> = (0..layout.n_blocks).collect();
    let positions = stack_positions_with(
        layout,
        class_k + 1,
        &slots,
        base_xy,
        TARGET_MIN_XY_M,
        base_draw,
        rng,
    )?;
    Ok(super::continuous_achieved(&positions))
}

/// `count` continuous goals of class `class_k`, drawn one after another from `rng` (the
/// evaluation's goals of one class). Panics as [`sample_continuous_goal`] does.
pub fn sample_continuous_class(
    layout: GoalLayout,
    class_k: usize,
    base_xy: [f32; 2],
    rng: &mut Rng,
    count: usize,
) -> Vec<Vec<f32>> {
    sample_continuous_class_with(layout, class_k, base_xy, BaseDraw::Anywhere, rng, count)
}

/// [`sample_continuous_class`] with the base drawn by `base_draw`.
pub fn sample_continuous_class_with(
    layout: GoalLayout,
    class_k: usize,
    base_xy: [f32; 2],
    base_draw: BaseDraw,
    rng: &mut Rng,
    count: usize,
) -> Vec<Vec<f32>> {
    (0..count)
        .map(|_| sample_continuous_goal_with(layout, class_k, base_xy, base_draw, rng))
        .collect()
}

/// A continuous goal of class `class_k` (0 = no stack, `k >= 1` = a stack of `k + 1`), as the
/// flattened `3 n` targets.
///
/// Block 0's target is the base, `base_xy + U(-0.15, 0.15)^2` at z = 0.425 (`base_xy` is the
/// gripper start xy); blocks `1..=k` are stacked on it in index order at z = `0.425 + 0.05 i`;
/// blocks `k + 1..n` get table targets at least 0.06 m (xy) from every earlier target
/// ([`stack_positions`] with the identity assignment and [`TARGET_MIN_XY_M`]).
///
/// Panics unless `class_k < continuous_class_count(layout)` (`class_k <= min(n - 1, 4)`); see
/// [`try_sample_continuous_goal`] for the checked form.
pub fn sample_continuous_goal(
    layout: GoalLayout,
    class_k: usize,
    base_xy: [f32; 2],
    rng: &mut Rng,
) -> Vec<f32> {
    sample_continuous_goal_with(layout, class_k, base_xy, BaseDraw::Anywhere, rng)
}

/// [`sample_continuous_goal`] with the base drawn by `base_draw` (the training run's rule:
/// [`BaseDraw::from_setting`]). Panics as [`sample_continuous_goal`] does.
pub fn sample_continuous_goal_with(
    layout: GoalLayout,
    class_k: usize,
    base_xy: [f32; 2],
    base_draw: BaseDraw,
    rng: &mut Rng,
) -> Vec<f32> {
    match try_sample_continuous_goal_with(layout, class_k, base_xy, base_draw, rng) {
        Ok(goal) => goal,
        Err(e) => panic!("{e}"),
    }
}
