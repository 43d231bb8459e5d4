//! Why an episode failed, read from its re-simulated states.
//!
//! [`classify`] gives every failed episode one [`FailureKind`]: the first of the rules below
//! that holds, in this priority order (the most specific cause first). Every rule reads only the
//! replayed [`Trajectory`] (block centres, grip point and finger openings after each step, the
//! achieved goal) and the desired goal; nothing the policy or the trace says about itself.
//!
//! 1. **top-first-carry**: at some step the grasped block carries a stack of two or more
//!    riders, one above the other (a carried stack of three or more), and at the last step that
//!    stack has collapsed: some rider is no longer directly above the block it rode on. The
//!    greedy top-first failure: an upper part built first, then carried, then toppled.
//! 2. **knocked-off-table**: at the last step some block's centre is below the table top
//!    ([`world::is_fallen`]), and some block was grasped before the first step at which a
//!    block that ends off the table went below it: knocked off while carrying, or dropped.
//! 3. **swept-off-table**: a block ends off the table, and nothing was grasped before it went
//!    off: pushed off by the hand.
//! 4. **never-grasped**: the goal puts some block off the table (it [needs a
//!    lift](goal_needs_a_lift)) and no block was grasped at any step. A goal that only moves
//!    blocks across the table can be met by pushing, so its failures go on to the next rules.
//! 5. **reached-then-undone**: the goal held at some step but not at the last.
//! 6. **one-predicate-short**: at the last step exactly one goal entry is unmet (semantic: one
//!    close or above predicate differs; continuous: one block is not placed).
//! 7. **goal-blocks-untouched**: no block that an unmet entry of the last step names moved
//!    more than [`TOUCH_M`] from where it started, at any step: the agent never worked on
//!    what was missing.
//! 8. **held-at-end**: a block is still grasped at the last step: carried, never released at
//!    its target.
//! 9. **stack-not-built**: at the last step some wanted above entry is unmet (semantic).
//! 10. **unwanted-stack**: at the last step some block is above another the goal wants it not
//!     above (semantic).
//! 11. **arrangement-off**: only close and far entries are unmet at the last step (semantic).
//! 12. **blocks-not-placed**: two or more blocks are off their targets (continuous).
//! 13. **other**: none of the above (an episode with no state to read, for one).
//!
//! Every failure also carries its [`UnmetEntries`] at the last step, by kind (close wanted but
//! far, far wanted but close, above wanted but not, not-above wanted but above; continuous:
//! blocks not placed), in the report's episode table.
//!
//! The words used by the rules:
//!
//! - a block's **rest height** is the centre height it would have resting on what is under it:
//!   on the table, [`BLOCK_REST_Z_M`]; on another block (xy within [`goals::ABOVE_XY_M`] and
//!   lower by more than [`goals::ABOVE_DZ_MIN_M`]), that block's centre plus one block height
//!   (the highest such support counts);
//! - a block is **lifted** when its centre is more than [`LIFT_M`] above its rest height;
//! - a block is **held** when the fingers are closed around it: its centre lies between the two
//!   pads' inner faces (along y), within [`HELD_DX_M`] of the grip point along x and
//!   [`HELD_DZ_M`] along z, and the pads are closer together than [`HELD_GAP_M`] (the builder
//!   approaches with them 6.4 cm apart; around a cube they close to about 4.1 cm);
//! - the **grasped** block is a block that is held and lifted;
//! - the grasped block's **riders** are the blocks standing on it one above another, each
//!   directly above the previous by [`goals::above`].

use crate::analysis::replay::{Trajectory, TrajectoryStep};
use crate::sim::goals::{self, GoalKind, GoalLayout};
use crate::sim::world::{self, BLOCK_HALF_M, BLOCK_REST_Z_M};

/// How far above its rest height a block's centre must be to count as lifted (m).
pub const LIFT_M: f32 = 0.01;
/// Largest x distance from the grip point of a held block's centre (m): the pads are 4 cm
/// wide, so a centre within 2.5 cm has most of a face between them.
pub const HELD_DX_M: f32 = 0.025;
/// Largest z distance from the grip point of a held block's centre (m): pads 3.2 cm tall and
/// a 5 cm block overlap by at least 1.1 cm.
pub const HELD_DZ_M: f32 = 0.03;
/// The pads are closed when their inner faces are closer than this (m), the sum of the two
/// finger openings.
pub const HELD_GAP_M: f32 = 0.055;
/// The fewest riders that make a carried stack of three.
pub const CARRIED_STACK_RIDERS: usize = 2;

/// How far a block's centre must move from where it started to count as touched (m).
pub const TOUCH_M: f32 = 0.01;

/// The kinds of failure, in the priority order [`classify`] checks them.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum FailureKind {
    TopFirstCarryCollapse,
    KnockedOffTable,
    SweptOffTable,
    NeverGrasped,
    ReachedThenUndone,
    OnePredicateShort,
    GoalBlocksUntouched,
    HeldAtEnd,
    StackNotBuilt,
    UnwantedStack,
    ArrangementOff,
    BlocksNotPlaced,
    Other,
}

// The stable names used in reports.
crate::named_enum!(FailureKind, "failure kind", {
    TopFirstCarryCollapse => "top-first-carry",
    KnockedOffTable => "knocked-off-table",
    SweptOffTable => "swept-off-table",
    NeverGrasped => "never-grasped",
    ReachedThenUndone => "reached-then-undone",
    OnePredicateShort => "one-predicate-short",
    GoalBlocksUntouched => "goal-blocks-untouched",
    HeldAtEnd => "held-at-end",
    StackNotBuilt => "stack-not-built",
    UnwantedStack => "unwanted-stack",
    ArrangementOff => "arrangement-off",
    BlocksNotPlaced => "blocks-not-placed",
    Other => "other",
});

impl FailureKind {
    /// Every kind, in priority order.
    pub const ALL: [FailureKind; 13] = [
        FailureKind::TopFirstCarryCollapse,
        FailureKind::KnockedOffTable,
        FailureKind::SweptOffTable,
        FailureKind::NeverGrasped,
        FailureKind::ReachedThenUndone,
        FailureKind::OnePredicateShort,
        FailureKind::GoalBlocksUntouched,
        FailureKind::HeldAtEnd,
        FailureKind::StackNotBuilt,
        FailureKind::UnwantedStack,
        FailureKind::ArrangementOff,
        FailureKind::BlocksNotPlaced,
        FailureKind::Other,
    ];

    /// The rule, in one line, as the report prints it.
    pub fn rule(&self) -> &'static str {
        match self {
            FailureKind::TopFirstCarryCollapse => {
                "a grasped block carried a stack of two or more riders, and at the last step a \
                 rider is no longer directly above the block it rode on"
            }
            FailureKind::KnockedOffTable => {
                "at the last step a block's centre is below the table top (z < 0.40 m), and a \
                 block was grasped before it went off (knocked off while carrying, or dropped)"
            }
            FailureKind::SweptOffTable => {
                "at the last step a block's centre is below the table top, and nothing was \
                 grasped before it went off (pushed off)"
            }
            FailureKind::NeverGrasped => {
                "the goal puts a block off the table (on another, or a target in the air), and \
                 no block was ever held between closed pads and lifted more than 1 cm above its \
                 rest height"
            }
            FailureKind::ReachedThenUndone => "the goal held at some step but not at the last",
            FailureKind::OnePredicateShort => {
                "at the last step exactly one goal entry is unmet (one predicate, or one block \
                 not placed)"
            }
            FailureKind::GoalBlocksUntouched => {
                "no block named by an unmet entry ever moved more than 1 cm from its start"
            }
            FailureKind::HeldAtEnd => {
                "a block is still grasped at the last step (never released at its target)"
            }
            FailureKind::StackNotBuilt => "at the last step a wanted above entry is unmet",
            FailureKind::UnwantedStack => {
                "at the last step a block is above another that the goal wants it not above"
            }
            FailureKind::ArrangementOff => "at the last step only close and far entries are unmet",
            FailureKind::BlocksNotPlaced => {
                "at the last step two or more blocks are off their targets (continuous goals)"
            }
            FailureKind::Other => "none of the above",
        }
    }
}

/// The goal entries the last step leaves unmet, by kind. Semantic goals fill the first four,
/// continuous goals `not_placed`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct UnmetEntries {
    /// Close wanted, the pair far apart.
    pub close: u8,
    /// Far wanted, the pair close.
    pub far: u8,
    /// Above wanted, not above.
    pub above: u8,
    /// Not above wanted, above.
    pub not_above: u8,
    /// Continuous: blocks not within reach of their targets.
    pub not_placed: u8,
}

impl UnmetEntries {
    /// The unmet entries of `achieved` against `goal`.
    pub fn of(layout: GoalLayout, kind: GoalKind, achieved: &[f32], goal: &[f32]) -> UnmetEntries {
        let mut u = UnmetEntries::default();
        let count = |n: usize| n.min(usize::from(u8::MAX)) as u8;
        match kind {
            GoalKind::Semantic => {
                let (mut c, mut f, mut a, mut na) = (0, 0, 0, 0);
                for (i, (ach, want)) in achieved.iter().zip(goal).enumerate() {
                    let (ach, want) = (*ach > 0.0, *want > 0.0);
                    if ach == want {
                        continue;
                    }
                    match (i < layout.n_close(), want) {
                        (true, true) => c += 1,
                        (true, false) => f += 1,
                        (false, true) => a += 1,
                        (false, false) => na += 1,
                    }
                }
                (u.close, u.far, u.above, u.not_above) = (count(c), count(f), count(a), count(na));
            }
            GoalKind::Continuous => {
                let n = goals::blocks_satisfied(kind, layout, achieved, goal)
                    .iter()
                    .filter(|placed| !**placed)
                    .count();
                u.not_placed = count(n);
            }
        }
        u
    }

    /// All unmet entries.
    pub fn total(&self) -> usize {
        [
            self.close,
            self.far,
            self.above,
            self.not_above,
            self.not_placed,
        ]
        .iter()
        .map(|&n| usize::from(n))
        .sum()
    }
}

/// The failure kind of an episode from its re-simulated `trajectory` and desired `goal` (of the
/// trajectory's goal kind); `None` when it succeeded at the last step. The rules and their
/// order are in the module documentation.
pub fn classify(
    layout: GoalLayout,
    goal: &[f32],
    trajectory: &Trajectory,
    success_last: bool,
    success_ever: bool,
) -> Option<FailureKind> {
    if success_last {
        return None;
    }
    let last = trajectory.steps.last();
    let unmet = last.map(|s| UnmetEntries::of(layout, trajectory.goal_kind, &s.achieved, goal));
    let kind = if carried_stack_collapsed(trajectory) {
        FailureKind::TopFirstCarryCollapse
    } else if last.is_some_and(|s| s.blocks.iter().any(|&p| world::is_fallen(p))) {
        if grasped_before_a_fall(trajectory) {
            FailureKind::KnockedOffTable
        } else {
            FailureKind::SweptOffTable
        }
    } else if goal_needs_a_lift(layout, trajectory.goal_kind, goal)
        && trajectory.steps.iter().all(|s| grasped_block(s).is_none())
    {
        FailureKind::NeverGrasped
    } else if success_ever {
        FailureKind::ReachedThenUndone
    } else if unmet.is_some_and(|u| u.total() == 1) {
        FailureKind::OnePredicateShort
    } else if let (Some(u), Some(s)) = (unmet, last) {
        let unmet_blocks = unmet_blocks(layout, trajectory.goal_kind, &s.achieved, goal);
        if !unmet_blocks.is_empty()
            && unmet_blocks
                .iter()
                .all(|&b| !block_ever_moved(trajectory, b))
        {
            FailureKind::GoalBlocksUntouched
        } else if grasped_block(s).is_some() {
            FailureKind::HeldAtEnd
        } else if u.above > 0 {
            FailureKind::StackNotBuilt
        } else if u.not_above > 0 {
            FailureKind::UnwantedStack
        } else if u.close + u.far > 0 {
            FailureKind::ArrangementOff
        } else if u.not_placed > 1 {
            FailureKind::BlocksNotPlaced
        } else {
            FailureKind::Other
        }
    } else {
        FailureKind::Other
    };
    Some(kind)
}

/// Whether some block was grasped before the first step at which a block that ends off the
/// table was below the table top.
fn grasped_before_a_fall(trajectory: &Trajectory) -> bool {
    let Some(last) = trajectory.steps.last() else {
        return false;
    };
    let fallen: Vec<usize> = (0..last.blocks.len())
        .filter(|&b| world::is_fallen(last.blocks[b]))
        .collect();
    for step in &trajectory.steps {
        if fallen.iter().any(|&b| world::is_fallen(step.blocks[b])) {
            return false;
        }
        if grasped_block(step).is_some() {
            return true;
        }
    }
    false
}

/// The blocks that the entries `achieved` leaves unmet name, in index order: both blocks of a
/// semantic pair, or the block of a continuous target.
pub fn unmet_blocks(
    layout: GoalLayout,
    kind: GoalKind,
    achieved: &[f32],
    goal: &[f32],
) -> Vec<usize> {
    let mut named = vec![false; layout.n_blocks];
    match kind {
        GoalKind::Semantic => {
            for (i, (a, d)) in achieved.iter().zip(goal).enumerate() {
                if (*a > 0.0) == (*d > 0.0) {
                    continue;
                }
                let (x, y) = if i < layout.n_close() {
                    layout.close_pair(i)
                } else {
                    layout.above_pair(i)
                };
                named[x] = true;
                named[y] = true;
            }
        }
        GoalKind::Continuous => {
            for (b, placed) in goals::blocks_satisfied(kind, layout, achieved, goal)
                .iter()
                .enumerate()
            {
                named[b] |= !placed;
            }
        }
    }
    (0..layout.n_blocks).filter(|&b| named[b]).collect()
}

/// Whether block `b`'s centre was ever more than [`TOUCH_M`] from where it started (the
/// trajectory's start state, or its first step when the start did not replay).
fn block_ever_moved(trajectory: &Trajectory, b: usize) -> bool {
    let Some(origin) = trajectory
        .start
        .as_ref()
        .or(trajectory.steps.first())
        .map(|s| s.blocks[b])
    else {
        return false;
    };
    trajectory.steps.iter().any(|s| {
        let p = s.blocks[b];
        let d2 =
            (p[0] - origin[0]).powi(2) + (p[1] - origin[1]).powi(2) + (p[2] - origin[2]).powi(2);
        d2 > TOUCH_M * TOUCH_M
    })
}

/// Whether `goal` (of `kind`) puts some block off the table, so that it cannot be met by
/// pushing alone: a semantic goal with a true above entry, or a continuous goal with a target
/// centre more than [`LIFT_M`] above a block resting on the table.
pub fn goal_needs_a_lift(layout: GoalLayout, kind: GoalKind, goal: &[f32]) -> bool {
    match kind {
        GoalKind::Semantic => goal[layout.n_close()..layout.semantic_len()]
            .iter()
            .any(|&e| e > 0.0),
        GoalKind::Continuous => (0..layout.n_blocks)
            .any(|b| goal[layout.continuous_entries(b)[2]] - BLOCK_REST_Z_M > LIFT_M),
    }
}

/// The rest height of block `b` among `blocks` (m): see the module documentation.
pub fn rest_height(blocks: &[[f32; 3]], b: usize) -> f32 {
    let p = blocks[b];
    blocks
        .iter()
        .enumerate()
        .filter(|&(o, q)| {
            o != b && xy_distance(p, *q) < goals::ABOVE_XY_M && p[2] - q[2] > goals::ABOVE_DZ_MIN_M
        })
        .map(|(_, q)| q[2] + 2.0 * BLOCK_HALF_M)
        .fold(BLOCK_REST_Z_M, f32::max)
}

/// Whether block `b` is lifted: its centre more than [`LIFT_M`] above its rest height.
pub fn is_lifted(blocks: &[[f32; 3]], b: usize) -> bool {
    blocks[b][2] - rest_height(blocks, b) > LIFT_M
}

/// Whether block `b` is held: between the pads, near the grip point, the pads closed.
pub fn is_held(step: &TrajectoryStep, b: usize) -> bool {
    let p = step.blocks[b];
    let g = step.grip;
    let [open_pos, open_neg] = step.fingers;
    let between = p[1] < g[1] + open_pos && p[1] > g[1] - open_neg;
    between
        && (p[0] - g[0]).abs() < HELD_DX_M
        && (p[2] - g[2]).abs() < HELD_DZ_M
        && open_pos + open_neg < HELD_GAP_M
}

/// The grasped block at `step` (held and lifted), if any; the lowest index if several qualify.
pub fn grasped_block(step: &TrajectoryStep) -> Option<usize> {
    (0..step.blocks.len()).find(|&b| is_held(step, b) && is_lifted(&step.blocks, b))
}

/// The stack standing on block `base`: `base` first, then each block directly above the
/// previous ([`goals::above`]; the lowest index where two qualify), never revisiting a block.
pub fn stack_on(blocks: &[[f32; 3]], base: usize) -> Vec<usize> {
    let mut chain = vec![base];
    loop {
        let top = blocks[*chain.last().expect("never empty")];
        let next = (0..blocks.len()).find(|o| !chain.contains(o) && goals::above(blocks[*o], top));
        match next {
            Some(o) => chain.push(o),
            None => return chain,
        }
    }
}

/// Every distinct carried stack of three or more in the trajectory: the grasped block first,
/// then its riders, in order of first appearance.
pub fn carried_stacks(trajectory: &Trajectory) -> Vec<Vec<usize>> {
    let mut out: Vec<Vec<usize>> = Vec::new();
    for step in &trajectory.steps {
        let Some(g) = grasped_block(step) else {
            continue;
        };
        let chain = stack_on(&step.blocks, g);
        if chain.len() > CARRIED_STACK_RIDERS && !out.contains(&chain) {
            out.push(chain);
        }
    }
    out
}

/// Whether some carried stack of three or more has collapsed by the last step: a rider no
/// longer directly above the block it rode on.
pub fn carried_stack_collapsed(trajectory: &Trajectory) -> bool {
    let Some(last) = trajectory.steps.last() else {
        return false;
    };
    carried_stacks(trajectory).iter().any(|chain| {
        chain
            .windows(2)
            .any(|w| !goals::above(last.blocks[w[1]], last.blocks[w[0]]))
    })
}

/// How many goal entries `achieved` leaves unmet: semantic entries whose sign differs, or
/// continuous blocks not placed ([`UnmetEntries::total`]).
pub fn unmet_entries(layout: GoalLayout, kind: GoalKind, achieved: &[f32], goal: &[f32]) -> usize {
    UnmetEntries::of(layout, kind, achieved, goal).total()
}

fn xy_distance(a: [f32; 3], b: [f32; 3]) -> f32 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    const Z0: f32 = BLOCK_REST_Z_M;
    const H: f32 = 2.0 * BLOCK_HALF_M;
    /// Fingers closed on a cube, and open.
    const CLOSED: [f32; 2] = [0.0205, 0.0205];
    const OPEN: [f32; 2] = [0.032, 0.032];

    fn layout() -> GoalLayout {
        GoalLayout::new(5).unwrap()
    }

    /// Five blocks in a row on the table, 10 cm apart.
    fn row() -> Vec<[f32; 3]> {
        (0..5).map(|i| [1.1 + 0.1 * i as f32, 0.75, Z0]).collect()
    }

    fn step(blocks: Vec<[f32; 3]>, grip: [f32; 3], fingers: [f32; 2]) -> TrajectoryStep {
        let achieved = goals::semantic_achieved(layout(), &blocks);
        let rotations = vec![[0.0, 0.0, 0.0, 1.0]; blocks.len()];
        TrajectoryStep {
            blocks,
            grip,
            fingers,
            achieved,
            rotations,
            reward: 0.0,
        }
    }

    fn trajectory(steps: Vec<TrajectoryStep>) -> Trajectory {
        Trajectory {
            goal_kind: GoalKind::Semantic,
            start: None,
            steps,
        }
    }

    /// The goal the last step achieves, with `flips` entries negated.
    fn goal_of(t: &Trajectory, flips: &[usize]) -> Vec<f32> {
        let mut g = t.steps.last().unwrap().achieved.clone();
        for &i in flips {
            g[i] = -g[i];
        }
        g
    }

    /// The hand idle above the table, fingers open, blocks as given.
    fn idle(blocks: Vec<[f32; 3]>) -> TrajectoryStep {
        step(blocks, [1.3, 0.75, 0.6], OPEN)
    }

    /// Block 0 grasped and carried 10 cm up, with blocks 1 and 2 (and `more`) stacked on it.
    fn carry_stack(riders: &[usize]) -> TrajectoryStep {
        let mut b = row();
        let base = [1.3, 0.7, Z0 + 0.1];
        b[0] = base;
        for (k, &r) in riders.iter().enumerate() {
            b[r] = [base[0], base[1], base[2] + H * (k + 1) as f32];
        }
        step(b, [base[0], base[1], base[2] - 0.001], CLOSED)
    }

    /// Block 0 lifted alone, 10 cm up.
    fn lift_one() -> TrajectoryStep {
        let mut b = row();
        b[0] = [1.1, 0.75, Z0 + 0.1];
        step(b, [1.1, 0.75, Z0 + 0.1], CLOSED)
    }

    #[test]
    fn names_are_stable_and_round_trip() {
        let names: Vec<&str> = FailureKind::ALL.iter().map(|k| k.name()).collect();
        assert_eq!(
            names,
            [
                "top-first-carry",
                "knocked-off-table",
                "swept-off-table",
                "never-grasped",
                "reached-then-undone",
                "one-predicate-short",
                "goal-blocks-untouched",
                "held-at-end",
                "stack-not-built",
                "unwanted-stack",
                "arrangement-off",
                "blocks-not-placed",
                "other"
            ]
        );
        for k in FailureKind::ALL {
            assert_eq!(FailureKind::from_name(k.name()), Some(k));
            assert!(!k.rule().is_empty() && !k.rule().contains('\n'));
        }
    }

    #[test]
    fn success_is_not_a_failure() {
        let t = trajectory(vec![idle(row())]);
        let g = goal_of(&t, &[3]);
        assert_eq!(classify(layout(), &g, &t, true, true), None);
    }

    #[test]
    fn rest_height_follows_the_support() {
        let mut b = row();
        assert_eq!(rest_height(&b, 0), Z0);
        b[1] = [b[0][0] + 0.01, b[0][1], Z0 + H + 0.002];
        assert_eq!(rest_height(&b, 1), Z0 + H);
        assert!(!is_lifted(&b, 1));
        b[1][2] += 0.02;
        assert!(is_lifted(&b, 1));
        // A cube on its edge (centre 1.04 cm up) but not held is not grasped.
        let mut tipped = row();
        tipped[2][2] = Z0 + 0.0104;
        assert_eq!(grasped_block(&step(tipped, [1.3, 0.75, 0.6], CLOSED)), None);
    }

    #[test]
    fn held_needs_closed_pads_around_the_block() {
        let s = lift_one();
        assert!(is_held(&s, 0));
        assert_eq!(grasped_block(&s), Some(0));
        let open = step(s.blocks.clone(), s.grip, OPEN);
        assert_eq!(grasped_block(&open), None);
        let beside = step(s.blocks.clone(), [1.1, 0.80, s.grip[2]], CLOSED);
        assert_eq!(grasped_block(&beside), None);
    }

    #[test]
    fn a_carried_stack_of_three_that_topples_is_top_first_carry() {
        let carried = carry_stack(&[1, 2]);
        // Then the top rider lands on the table beside the stack, and a block is knocked off
        // too: the carry rule comes first.
        let mut after = carried.blocks.clone();
        after[2] = [1.36, 0.7, Z0];
        after[4] = [1.6, 0.75, 0.025];
        let t = trajectory(vec![
            idle(row()),
            carried.clone(),
            step(after, carried.grip, CLOSED),
        ]);
        assert_eq!(carried_stacks(&t), vec![vec![0, 1, 2]]);
        let g = goal_of(&t, &[0, 5, 9]);
        assert_eq!(
            classify(layout(), &g, &t, false, false),
            Some(FailureKind::TopFirstCarryCollapse)
        );
    }

    #[test]
    fn a_carried_stack_that_stays_up_is_not_top_first_carry() {
        let carried = carry_stack(&[1, 2]);
        let t = trajectory(vec![idle(row()), carried.clone(), carried]);
        assert!(!carried_stack_collapsed(&t));
        let g = goal_of(&t, &[0, 5, 9]);
        // Still carried at the end.
        assert_eq!(
            classify(layout(), &g, &t, false, false),
            Some(FailureKind::HeldAtEnd)
        );
    }

    #[test]
    fn a_carried_pair_that_topples_is_not_top_first_carry() {
        let carried = carry_stack(&[1]);
        let mut after = carried.blocks.clone();
        after[1] = [1.36, 0.7, Z0];
        let t = trajectory(vec![carried.clone(), step(after, carried.grip, CLOSED)]);
        assert!(carried_stacks(&t).is_empty());
        let g = goal_of(&t, &[0, 5, 9]);
        assert_eq!(
            classify(layout(), &g, &t, false, false),
            Some(FailureKind::HeldAtEnd)
        );
    }

    #[test]
    fn a_block_below_the_table_top_is_knocked_off() {
        let mut end = row();
        end[3] = [1.6, 0.75, 0.025];
        let t = trajectory(vec![lift_one(), idle(end.clone())]);
        let g = goal_of(&t, &[0, 5, 9]);
        assert_eq!(
            classify(layout(), &g, &t, false, true),
            Some(FailureKind::KnockedOffTable)
        );
        // The same fall with nothing grasped before it was a push: swept off.
        let t = trajectory(vec![idle(row()), idle(end.clone()), lift_one_after(&end)]);
        assert_eq!(
            classify(layout(), &g, &t, false, true),
            Some(FailureKind::SweptOffTable)
        );
    }

    /// `blocks` with block 0 then lifted, 10 cm up.
    fn lift_one_after(blocks: &[[f32; 3]]) -> TrajectoryStep {
        let mut b = blocks.to_vec();
        b[0] = [1.1, 0.75, Z0 + 0.1];
        step(b, [1.1, 0.75, Z0 + 0.1], CLOSED)
    }

    #[test]
    fn no_lift_is_never_grasped() {
        // Fingers closed around block 0 on the table, and block 1 pushed: nothing lifted.
        let mut pushed = row();
        pushed[1][0] += 0.03;
        let t = trajectory(vec![
            step(row(), [1.1, 0.75, Z0], CLOSED),
            idle(pushed.clone()),
        ]);
        // A goal with block 2 on block 3, even with the goal reached on the way and one
        // predicate short at the end.
        let l = layout();
        let g = goal_of(&t, &[l.above_index(2, 3)]);
        assert!(goal_needs_a_lift(l, GoalKind::Semantic, &g));
        assert_eq!(
            classify(l, &g, &t, false, true),
            Some(FailureKind::NeverGrasped)
        );
        assert_eq!(
            classify(l, &g, &trajectory(vec![]), false, false),
            Some(FailureKind::NeverGrasped)
        );
    }

    #[test]
    fn a_push_goal_failed_without_a_grasp_is_not_never_grasped() {
        // A C1-like goal (block 0 close to block 1, nothing above anything) can be met by
        // pushing: failing it without a grasp says nothing about grasping.
        let l = layout();
        let mut pushed = row();
        pushed[1][0] += 0.03;
        let t = trajectory(vec![idle(row()), idle(pushed)]);
        let g = goal_of(&t, &[l.close_index(3, 4)]);
        assert!(!goal_needs_a_lift(l, GoalKind::Semantic, &g));
        assert_eq!(
            classify(l, &g, &t, false, false),
            Some(FailureKind::OnePredicateShort)
        );
        assert_eq!(
            classify(l, &g, &t, false, true),
            Some(FailureKind::ReachedThenUndone)
        );
        // Continuous: table targets need no lift; a target one block up does.
        let mut ct = t.clone();
        ct.goal_kind = GoalKind::Continuous;
        for s in &mut ct.steps {
            s.achieved = goals::continuous_achieved(&s.blocks);
        }
        let mut cg = ct.steps.last().unwrap().achieved.clone();
        cg[0] += 0.1; // block 0's target 10 cm along x, on the table
        assert!(!goal_needs_a_lift(l, GoalKind::Continuous, &cg));
        assert_eq!(
            classify(l, &cg, &ct, false, false),
            Some(FailureKind::OnePredicateShort)
        );
        cg[2] += H; // and one block up
        assert!(goal_needs_a_lift(l, GoalKind::Continuous, &cg));
        assert_eq!(
            classify(l, &cg, &ct, false, false),
            Some(FailureKind::NeverGrasped)
        );
    }

    #[test]
    fn goal_reached_then_lost_is_reached_then_undone() {
        let t = trajectory(vec![lift_one(), idle(row())]);
        let g = goal_of(&t, &[3]);
        assert_eq!(
            classify(layout(), &g, &t, false, true),
            Some(FailureKind::ReachedThenUndone)
        );
    }

    #[test]
    fn one_unmet_entry_is_one_predicate_short() {
        let t = trajectory(vec![lift_one(), idle(row())]);
        let l = layout();
        let g = goal_of(&t, &[l.above_index(2, 3)]);
        assert_eq!(
            classify(l, &g, &t, false, false),
            Some(FailureKind::OnePredicateShort)
        );
        // Two entries unmet, on blocks nothing moved.
        let g = goal_of(&t, &[l.above_index(2, 3), l.close_index(2, 3)]);
        assert_eq!(
            classify(l, &g, &t, false, false),
            Some(FailureKind::GoalBlocksUntouched)
        );
        let last = &t.steps.last().unwrap().achieved;
        let u = UnmetEntries::of(l, GoalKind::Semantic, last, &g);
        assert_eq!(
            (u.close, u.far, u.above, u.not_above, u.total()),
            (1, 0, 1, 0, 2)
        );
        assert_eq!(unmet_blocks(l, GoalKind::Semantic, last, &g), vec![2, 3]);
    }

    /// A grasp of block 0 first, then the row with block 2 pushed 3 cm towards block 3.
    fn grasp_then_push_block_2() -> Trajectory {
        let mut pushed = row();
        pushed[2][0] += 0.03;
        trajectory(vec![idle(row()), lift_one(), idle(pushed)])
    }

    #[test]
    fn a_wanted_stack_missing_on_worked_blocks_is_stack_not_built() {
        let t = grasp_then_push_block_2();
        let l = layout();
        let g = goal_of(&t, &[l.above_index(2, 3), l.close_index(2, 3)]);
        assert_eq!(
            classify(l, &g, &t, false, false),
            Some(FailureKind::StackNotBuilt)
        );
    }

    #[test]
    fn a_stack_the_goal_does_not_want_is_unwanted_stack() {
        // Block 2 ends on block 3; the goal wants it not above, and block 0 close to block 4.
        let mut stacked = row();
        stacked[2] = [stacked[3][0], stacked[3][1], Z0 + H];
        let t = trajectory(vec![idle(row()), lift_one(), idle(stacked)]);
        let l = layout();
        let g = goal_of(&t, &[l.above_index(2, 3), l.close_index(0, 4)]);
        assert!(!goal_needs_a_lift(l, GoalKind::Semantic, &g));
        let u = UnmetEntries::of(l, GoalKind::Semantic, &t.steps[2].achieved, &g);
        assert_eq!((u.close, u.not_above), (1, 1));
        assert_eq!(
            classify(l, &g, &t, false, false),
            Some(FailureKind::UnwantedStack)
        );
    }

    #[test]
    fn close_and_far_entries_alone_unmet_are_arrangement_off() {
        let t = grasp_then_push_block_2();
        let l = layout();
        // Blocks 2 and 3 wanted close (they are not), 1 and 2 wanted close too.
        let g = goal_of(&t, &[l.close_index(2, 3), l.close_index(1, 2)]);
        assert_eq!(
            classify(l, &g, &t, false, false),
            Some(FailureKind::ArrangementOff)
        );
    }

    #[test]
    fn continuous_goals_count_unplaced_blocks() {
        let l = layout();
        let mut t = trajectory(vec![lift_one(), idle(row())]);
        t.goal_kind = GoalKind::Continuous;
        for s in &mut t.steps {
            s.achieved = goals::continuous_achieved(&s.blocks);
        }
        let mut g = t.steps.last().unwrap().achieved.clone();
        g[2] += 0.1; // block 0's target 10 cm up
        assert_eq!(
            classify(l, &g, &t, false, false),
            Some(FailureKind::OnePredicateShort)
        );
        g[5] += 0.1; // and block 1's
        assert_eq!(
            classify(l, &g, &t, false, false),
            Some(FailureKind::BlocksNotPlaced)
        );
        let u = UnmetEntries::of(l, GoalKind::Continuous, &t.steps[1].achieved, &g);
        assert_eq!((u.not_placed, u.total()), (2, 2));
        // Nothing in the trajectory, and a goal a push could meet: no state to read.
        let row_goal = goals::semantic_achieved(l, &row());
        let mut push_goal = row_goal.clone();
        push_goal[l.close_index(3, 4)] = 1.0;
        assert_eq!(
            classify(l, &push_goal, &trajectory(vec![]), false, false),
            Some(FailureKind::Other)
        );
    }
}
