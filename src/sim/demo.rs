//! The scripted builder: a pick-and-place controller that builds a semantic goal through the
//! same 4-D action interface an agent has. It proves that every evaluation class is physically
//! reachable, and its top-first strategy produces the canonical greedy failure (a carried stack
//! of three collapses on S4).
//!
//! Two stages: [`plan`] turns a goal and the current block positions into target positions (a
//! layout whose predicates are exactly the goal, with margins) and an ordered list of moves;
//! [`Builder`] executes the moves as a state machine, one action per control step.

use crate::sim::goals::{self, GoalLayout};
use crate::sim::rng::Rng;
use crate::sim::world::{World, BLOCK_HALF_M, BLOCK_REST_Z_M};

/// How the builder orders a stack.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Strategy {
    /// Every block placed on its final support, lowest first.
    BottomUp,
    /// A stack's upper part is built first, on its own lowest block, and then carried onto the
    /// next block down, recursively: a on b, then (a, b) onto c, then (a, b, c) onto d.
    TopFirst,
}

crate::named_enum!(Strategy, "strategy", {
    BottomUp => "bottom-up",
    TopFirst => "top-first",
});

/// Where a move puts its block down.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Target {
    /// Centre at this position (m).
    At([f32; 3]),
    /// Directly on top of this block, wherever it stands when the move starts.
    Onto(usize),
}

/// One pick-and-place: grasp `block` (and whatever stands on it) and put it down at `target`.
#[derive(Clone, Debug, PartialEq)]
pub struct Move {
    pub block: usize,
    pub target: Target,
}

/// Why no plan was found.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum PlanError {
    #[error("goal has {found} entries, a {n_blocks}-block semantic goal has {expected}")]
    GoalLength {
        n_blocks: usize,
        expected: usize,
        found: usize,
    },
    #[error("goal is not physically consistent: {reason}")]
    Inconsistent { reason: String },
    #[error("no layout satisfying the goal was found in {attempts} attempts")]
    NoLayout { attempts: usize },
}

/// Spacing of two blocks that must be close but not stacked (m): between 0.05 (touching) and
/// the 0.09 threshold, with margin on both sides.
const CLOSE_SPACING_M: f32 = 0.064;
/// Spacing of a pyramid's two base blocks (m): the top block must be within 0.05 (xy) of both.
const PYRAMID_BASE_SPACING_M: f32 = 0.056;
/// Side-by-side neighbours closer than both of these (m) put a finger on each other.
const FINGER_CLEAR_X_M: f32 = 0.053;
const FINGER_CLEAR_Y_M: f32 = 0.075;
/// Target area for new sites (m), inside the table with room for the fingers.
const SITE_MIN: [f32; 2] = [1.13, 0.52];
const SITE_MAX: [f32; 2] = [1.50, 0.98];

/// The structures a semantic goal describes, read from its above and close entries.
struct GoalGraph {
    n: usize,
    /// below[a] = the blocks a must be directly above.
    below: Vec<Vec<usize>>,
    close: Vec<Vec<bool>>,
}

fn read_goal(layout: GoalLayout, goal: &[f32]) -> Result<GoalGraph, PlanError> {
    let n = layout.n_blocks;
    if goal.len() != layout.semantic_len() {
        return Err(PlanError::GoalLength {
            n_blocks: n,
            expected: layout.semantic_len(),
            found: goal.len(),
        });
    }
    let mut below = vec![Vec::new(); n];
    let mut close = vec![vec![false; n]; n];
    for a in 0..n {
        for b in 0..n {
            if a != b && goal[layout.above_index(a, b)] > 0.0 {
                below[a].push(b);
            }
            if a < b && goal[layout.close_index(a, b)] > 0.0 {
                close[a][b] = true;
                close[b][a] = true;
            }
        }
    }
    for a in 0..n {
        for &b in &below[a] {
            if !close[a][b] {
                return Err(PlanError::Inconsistent {
                    reason: format!("block {a} above {b} but not close to it"),
                });
            }
            if below[b].contains(&a) {
                return Err(PlanError::Inconsistent {
                    reason: format!("blocks {a} and {b} above each other"),
                });
            }
        }
        if below[a].len() > 2 {
            return Err(PlanError::Inconsistent {
                reason: format!("block {a} above more than two blocks"),
            });
        }
    }
    Ok(GoalGraph { n, below, close })
}

/// Height level of every block (0 on the table), from the above relations.
fn levels(g: &GoalGraph) -> Result<Vec<usize>, PlanError> {
    let mut level = vec![usize::MAX; g.n];
    for _ in 0..=g.n {
        let mut changed = false;
        for a in 0..g.n {
            let l = if g.below[a].is_empty() {
                Some(0)
            } else if g.below[a].iter().all(|&b| level[b] != usize::MAX) {
                Some(1 + g.below[a].iter().map(|&b| level[b]).max().unwrap_or(0))
            } else {
                None
            };
            if let Some(l) = l {
                if level[a] != l {
                    level[a] = l;
                    changed = true;
                }
            }
        }
        if !changed {
            break;
        }
    }
    if level.contains(&usize::MAX) {
        return Err(PlanError::Inconsistent {
            reason: "above relations form a cycle".into(),
        });
    }
    Ok(level)
}

/// Connected components of the relation graph (above or close), each sorted; in order of their
/// smallest block.
fn components(g: &GoalGraph) -> Vec<Vec<usize>> {
    let mut comp = vec![usize::MAX; g.n];
    let mut out: Vec<Vec<usize>> = Vec::new();
    for s in 0..g.n {
        if comp[s] != usize::MAX {
            continue;
        }
        let id = out.len();
        let mut members = vec![s];
        comp[s] = id;
        let mut i = 0;
        while i < members.len() {
            let a = members[i];
            for b in 0..g.n {
                if comp[b] == usize::MAX
                    && (g.close[a][b] || g.below[a].contains(&b) || g.below[b].contains(&a))
                {
                    comp[b] = id;
                    members.push(b);
                }
            }
            i += 1;
        }
        members.sort_unstable();
        out.push(members);
    }
    out
}

/// Relative layout of one component: offsets from its anchor (the first table-level block,
/// which may stay where it is). Randomised over `rng` where the structure allows choices.
fn component_layout(
    g: &GoalGraph,
    level: &[usize],
    members: &[usize],
    rng: &mut Rng,
) -> Option<Vec<(usize, [f32; 3])>> {
    let base: Vec<usize> = members.iter().copied().filter(|&m| level[m] == 0).collect();
    let mut xy: Vec<Option<[f32; 2]>> = vec![None; g.n];
    // Table-level blocks: breadth-first over close-only pairs and shared upper blocks
    // (a pyramid's two bases), at fixed spacing and a random direction.
    let anchor = *base.first()?;
    xy[anchor] = Some([0.0, 0.0]);
    let mut frontier = vec![anchor];
    while let Some(a) = frontier.pop() {
        for &b in &base {
            if xy[b].is_some() {
                continue;
            }
            let shares_top = members
                .iter()
                .any(|&c| g.below[c].contains(&a) && g.below[c].contains(&b));
            if !(g.close[a][b] || shares_top) {
                continue;
            }
            // Neighbours side by side along x, or 7.7 cm apart along y (where the fingers
            // close: nearer, a finger would land on the neighbour), or on the slant of a
            // triangle. Pyramid bases along x, a little apart.
            let [ax, ay] = xy[a]?;
            let sign = if rng.bernoulli(0.5) { 1.0 } else { -1.0 };
            let [dx, dy] = if shares_top {
                [sign * PYRAMID_BASE_SPACING_M, 0.0]
            } else {
                match rng.index(3) {
                    0 => [sign * rng.range_f32(CLOSE_SPACING_M, 0.068), 0.0],
                    1 => [0.0, sign * rng.range_f32(0.076, 0.079)],
                    _ => [
                        sign * 0.031,
                        if rng.bernoulli(0.5) { 0.0755 } else { -0.0755 },
                    ],
                }
            };
            xy[b] = Some([ax + dx, ay + dy]);
            frontier.push(b);
        }
    }
    if base.iter().any(|&b| xy[b].is_none()) {
        // Two table-level blocks not connected through close pairs: not a single structure.
        return None;
    }
    // Upper blocks: at the mean xy of what they rest on, one level up.
    let mut order: Vec<usize> = members.to_vec();
    order.sort_by_key(|&m| level[m]);
    let mut out = Vec::with_capacity(members.len());
    for &m in &order {
        if level[m] > 0 {
            let sup = &g.below[m];
            let mut p = [0.0f32; 2];
            for &s in sup {
                let q = xy[s]?;
                p[0] += q[0] / sup.len() as f32;
                p[1] += q[1] / sup.len() as f32;
            }
            xy[m] = Some(p);
        }
        let [x, y] = xy[m]?;
        out.push((
            m,
            [x, y, BLOCK_REST_Z_M + 2.0 * BLOCK_HALF_M * level[m] as f32],
        ));
    }
    Some(out)
}

/// Whether the predicted final positions realise exactly `goal`, with margins so that the
/// small errors of real placement cannot flip a predicate.
fn layout_is_robust(layout: GoalLayout, goal: &[f32], pos: &[[f32; 3]], moved: &[bool]) -> bool {
    if goals::semantic_achieved(layout, pos) != goal {
        return false;
    }
    let n = layout.n_blocks;
    for a in 0..n {
        for b in 0..n {
            if a == b {
                continue;
            }
            let d = dist3(pos[a], pos[b]);
            let close = goal[layout.close_index(a, b)] > 0.0;
            if close && d > goals::CLOSE_DIST_M - 0.008 {
                return false;
            }
            // Blocks that stay put are exactly where they are; placed ones err by a few mm.
            let margin = if moved[a] || moved[b] { 0.007 } else { 0.0015 };
            if !close && d < goals::CLOSE_DIST_M + margin {
                return false;
            }
            // The second of two neighbours to be placed would have a finger land on the first
            // when they stand side by side along y (the fingers' axis).
            let table_pair = (pos[a][2] - pos[b][2]).abs() < 0.01;
            if (moved[a] || moved[b])
                && table_pair
                && (pos[a][0] - pos[b][0]).abs() < FINGER_CLEAR_X_M
                && (pos[a][1] - pos[b][1]).abs() < FINGER_CLEAR_Y_M
            {
                return false;
            }
        }
    }
    pos.iter().all(|p| {
        (SITE_MIN[0] - 0.03..=SITE_MAX[0] + 0.03).contains(&p[0])
            && (SITE_MIN[1] - 0.03..=SITE_MAX[1] + 0.03).contains(&p[1])
    })
}

/// Two blocks at the same height side by side along y, near enough that the fingers around one
/// touch the other.
fn finger_conflict(a: [f32; 3], b: [f32; 3]) -> bool {
    (a[2] - b[2]).abs() < 0.01
        && (a[0] - b[0]).abs() < FINGER_CLEAR_X_M
        && (a[1] - b[1]).abs() < FINGER_CLEAR_Y_M
}

fn dist3(a: [f32; 3], b: [f32; 3]) -> f32 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

fn dist_xy(a: [f32; 3], b: [f32; 3]) -> f32 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

/// Target positions for every block and the ordered moves that reach them from `current`.
/// Deterministic given `rng`'s state.
pub fn plan(
    layout: GoalLayout,
    goal: &[f32],
    current: &[[f32; 3]],
    strategy: Strategy,
    rng: &mut Rng,
) -> Result<Vec<Move>, PlanError> {
    let g = read_goal(layout, goal)?;
    let level = levels(&g)?;
    let (target, moved) = layout_targets(layout, goal, &g, &level, current, rng)?;
    Ok(order_moves(&g, &level, &target, &moved, strategy))
}

/// A configuration of block centres (m) that satisfies the semantic `goal`, reached from
/// `current` with as few moves and as little carrying as the search finds: the goal's target
/// configuration, as the scripted demonstrations build it. Deterministic given `rng`'s state.
pub fn target_configuration(
    layout: GoalLayout,
    goal: &[f32],
    current: &[[f32; 3]],
    rng: &mut Rng,
) -> Result<Vec<[f32; 3]>, PlanError> {
    let g = read_goal(layout, goal)?;
    let level = levels(&g)?;
    Ok(layout_targets(layout, goal, &g, &level, current, rng)?.0)
}

/// The search behind [`plan`] and [`target_configuration`]: target centres and which blocks
/// move.
fn layout_targets(
    layout: GoalLayout,
    goal: &[f32],
    g: &GoalGraph,
    level: &[usize],
    current: &[[f32; 3]],
    rng: &mut Rng,
) -> Result<(Vec<[f32; 3]>, Vec<bool>), PlanError> {
    let comps = components(g);
    const ATTEMPTS: usize = 4000;
    let mut best: Option<(f32, Vec<[f32; 3]>, Vec<bool>)> = None;
    let mut found = 0;
    for attempt in 0..ATTEMPTS {
        let mut target = current.to_vec();
        let mut moved = vec![false; g.n];
        let mut ok = true;
        for members in &comps {
            let Some(rel) = component_layout(g, level, members, rng) else {
                ok = false;
                break;
            };
            // The anchor stays where it is in early attempts (fewer moves); later attempts
            // move whole structures to random sites.
            let anchor = rel[0].0;
            let stay = attempt < ATTEMPTS / 4 && rng.bernoulli(0.8);
            let origin = if stay {
                [current[anchor][0], current[anchor][1]]
            } else {
                [
                    rng.range_f32(SITE_MIN[0], SITE_MAX[0]),
                    rng.range_f32(SITE_MIN[1], SITE_MAX[1]),
                ]
            };
            for &(m, off) in &rel {
                let t = [origin[0] + off[0], origin[1] + off[1], off[2]];
                let needs_move = dist3(t, current[m]) > 0.004;
                moved[m] = needs_move;
                target[m] = if needs_move { t } else { current[m] };
            }
        }
        if !ok || !layout_is_robust(layout, goal, &target, &moved) {
            continue;
        }
        // Every moved block's target must be clear of the blocks that will still stand where
        // they are when it is placed (those not moved), except its own supports.
        let clear = (0..g.n).filter(|&m| moved[m]).all(|m| {
            (0..g.n).all(|o| {
                o == m
                    || g.below[m].contains(&o)
                    || is_support_chain(g, m, o)
                    || dist_xy(target[m], current[o]) > 0.085
            }) && (0..g.n).all(|o| {
                // Picking m up where it stands must not put a finger on a placed block.
                o == m || !moved[o] || !finger_conflict(current[m], target[o])
            })
        });
        if !clear {
            continue;
        }
        // Cost: the number of moves first, then the distance carried.
        let n_moves = moved.iter().filter(|&&m| m).count();
        let carried: f32 = (0..g.n)
            .filter(|&m| moved[m])
            .map(|m| dist_xy(target[m], current[m]))
            .sum();
        let cost = n_moves as f32 + carried;
        if best.as_ref().is_none_or(|(c, _, _)| cost < *c) {
            best = Some((cost, target, moved));
        }
        found += 1;
        if found >= 40 {
            break;
        }
    }
    match best {
        Some((_, target, moved)) => Ok((target, moved)),
        None => Err(PlanError::NoLayout { attempts: ATTEMPTS }),
    }
}

/// Whether `o` is somewhere below `m` in the goal's support structure.
fn is_support_chain(g: &GoalGraph, m: usize, o: usize) -> bool {
    let mut stack = g.below[m].clone();
    while let Some(b) = stack.pop() {
        if b == o {
            return true;
        }
        stack.extend(g.below[b].iter().copied());
    }
    false
}

fn order_moves(
    g: &GoalGraph,
    level: &[usize],
    target: &[[f32; 3]],
    moved: &[bool],
    strategy: Strategy,
) -> Vec<Move> {
    let mut blocks: Vec<usize> = (0..g.n).filter(|&m| moved[m]).collect();
    blocks.sort_by_key(|&m| (level[m], m));
    let at = |m: usize| Move {
        block: m,
        target: Target::At(target[m]),
    };
    if strategy == Strategy::BottomUp {
        return blocks.iter().map(|&m| at(m)).collect();
    }
    // Top-first: every single-support chain (a stack) of three or more is built from the top
    // down: the top block onto the one under it where that one stands, then each growing upper
    // part carried by its lowest block onto the next block down. Pyramids and flat structures
    // keep the bottom-up order.
    let mut out = Vec::new();
    let mut done = vec![false; g.n];
    for &m in &blocks {
        if done[m] {
            continue;
        }
        let chain = stack_chain_through(g, m); // chain[0] = base, last = top
        if chain.len() >= 3 && chain.iter().all(|&c| g.below[c].len() <= 1) {
            if moved[chain[0]] {
                out.push(at(chain[0]));
            }
            for i in (0..chain.len() - 1).rev() {
                out.push(Move {
                    block: chain[i + 1],
                    target: Target::Onto(chain[i]),
                });
            }
            for &c in &chain {
                done[c] = true;
            }
        } else {
            out.push(at(m));
            done[m] = true;
        }
    }
    out
}

/// The single-support chain through `m`, from its base to its top.
fn stack_chain_through(g: &GoalGraph, m: usize) -> Vec<usize> {
    let mut base = m;
    while g.below[base].len() == 1 {
        base = g.below[base][0];
    }
    let mut chain = vec![base];
    loop {
        let last = *chain.last().unwrap();
        let above: Vec<usize> = (0..g.n).filter(|&a| g.below[a] == [last]).collect();
        if above.len() != 1 {
            break;
        }
        chain.push(above[0]);
    }
    chain
}

/// Phases of one pick-and-place.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Phase {
    /// Up to travel height, over the block, down to it with the fingers open.
    Approach,
    /// Squeeze.
    Close,
    /// Up, over the target, down until the block sits there.
    Carry,
    /// Open and leave.
    Release,
}

/// Executes a plan one control step at a time.
pub struct Builder {
    moves: Vec<Move>,
    current: usize,
    phase: Phase,
    phase_steps: u32,
    /// Travel height of the grip point for the move in progress (m).
    travel_z: f32,
    /// Target of the move in progress, resolved when the block is grasped (m).
    resolved_target: [f32; 3],
    /// Set once the hand is over its goal and going down; cleared by the next phase. Keeps
    /// the hand from bobbing up when the xy error flickers over the threshold.
    descending: bool,
    /// Grip point at the previous step (m): its change is the hand's speed.
    last_grip: [f32; 3],
    /// Blocks standing on the carried one in the move in progress.
    riders: usize,
    /// Motion part of the previous action, for the carry's ramp.
    last_a: [f32; 3],
    /// How a stack is carried: largest horizontal action, and its largest change per step.
    carry_max: f32,
    carry_ramp: f32,
}

/// Opening used when approaching a block (m): wide enough for a 5 cm cube with room to spare,
/// narrow enough to spare its neighbours.
const APPROACH_OPENING_M: f32 = 0.032;
/// Opening when letting go (m): just clear of the block's faces, to spare its neighbours.
const RELEASE_OPENING_M: f32 = 0.031;
/// Carrying a stack: largest horizontal action (x 0.05 m per step) and its largest change per
/// step.
pub const CARRY_MAX_ACTION: f32 = 0.6;
pub const CARRY_RAMP_PER_STEP: f32 = 0.1;
/// Grip point height relative to a block's centre when grasping (m).
const GRASP_DZ_M: f32 = -0.002;
/// Clearance of a carried block's bottom above everything on the way (m).
const TRAVEL_CLEARANCE_M: f32 = 0.03;

impl Builder {
    pub fn new(moves: Vec<Move>) -> Builder {
        Builder {
            moves,
            current: 0,
            phase: Phase::Approach,
            phase_steps: 0,
            travel_z: 0.0,
            resolved_target: [0.0; 3],
            descending: false,
            last_grip: [0.0; 3],
            riders: 0,
            last_a: [0.0; 3],
            carry_max: CARRY_MAX_ACTION,
            carry_ramp: CARRY_RAMP_PER_STEP,
        }
    }

    /// Sets how a stack is carried: the largest horizontal and vertical action and its largest
    /// change per step (defaults [`CARRY_MAX_ACTION`], [`CARRY_RAMP_PER_STEP`]).
    pub fn with_carry(mut self, max_action: f32, ramp_per_step: f32) -> Builder {
        self.carry_max = max_action;
        self.carry_ramp = ramp_per_step;
        self
    }

    /// Whether every move has been carried out.
    pub fn finished(&self) -> bool {
        self.current >= self.moves.len()
    }

    /// The action for the next control step, from the world as it is now.
    pub fn act(&mut self, world: &World) -> [f32; 4] {
        let open = world.finger_openings();
        let opening = 0.5 * (open[0] + open[1]);
        let Some(mv) = self.moves.get(self.current).cloned() else {
            // Done: straight up, fingers held just clear of the last block (opening them wide
            // could shove a neighbour).
            return [
                0.0,
                0.0,
                0.5,
                (RELEASE_OPENING_M - opening).clamp(-1.0, 1.0),
            ];
        };
        let grip = world.grip_position();
        let hand_step = dist3(grip, self.last_grip);
        self.last_grip = grip;
        let blocks = world.block_positions();
        let b = blocks[mv.block];
        let highest = blocks.iter().map(|p| p[2]).fold(BLOCK_REST_Z_M, f32::max);
        self.phase_steps += 1;
        // Actions move the hand's target, which the hand follows with a lag: steer the point
        // the command is added to (the hand itself under the relative command, the last
        // target under the accumulated one, where steering the hand would overshoot).
        let hand_target = world.hand_target();
        let origin = world.command_origin();
        let scale = world.config().action_scale_m;
        let toward = |to: [f32; 3], gain: f32| -> [f32; 3] {
            let mut a = [0.0; 3];
            for i in 0..3 {
                a[i] = ((to[i] - origin[i]) / scale * gain).clamp(-1.0, 1.0);
            }
            a
        };
        let near = |to: [f32; 3], tol: f32| dist3(to, grip) < tol;
        let open_to = |w: f32| (w - opening).clamp(-1.0, 1.0);
        // Horizontal motion waits until the hand is nearly at travel height.
        let gate = |z_goal: f32| ((grip[2] - (z_goal - 0.035)) / 0.025).clamp(0.0, 1.0);
        match self.phase {
            Phase::Approach => {
                self.travel_z =
                    (highest + 2.0 * BLOCK_HALF_M + TRAVEL_CLEARANCE_M).max(b[2] + 0.06);
                let xy_err = dist_xy(b, grip);
                let grasp = [b[0], b[1], b[2] + GRASP_DZ_M];
                // Down only once the hand has caught up with its target: a hand still coasting
                // would come down beside the block.
                let settled = dist3(hand_target, grip) < 0.006 && hand_step < 0.004;
                self.descending |= xy_err < 0.006 && settled;
                let mut a = if self.descending {
                    toward(grasp, 1.0)
                } else {
                    let mut a = toward([b[0], b[1], self.travel_z], 1.0);
                    let g = gate(self.travel_z);
                    a[0] *= g;
                    a[1] *= g;
                    a
                };
                if near(grasp, 0.005) || (xy_err < 0.008 && self.phase_steps > 60) {
                    self.next(Phase::Close);
                }
                if self.descending && grip[2] - grasp[2] > 0.02 {
                    a[2] = a[2].min(-0.2);
                }
                [a[0], a[1], a[2], open_to(APPROACH_OPENING_M)]
            }
            Phase::Close => {
                let a = toward([b[0], b[1], b[2] + GRASP_DZ_M], 1.0);
                if self.phase_steps >= 3 {
                    self.resolved_target = self.resolve_target(&mv, &blocks);
                    let top_of_target = self.resolved_target[2];
                    self.travel_z = (highest + 2.0 * BLOCK_HALF_M + TRAVEL_CLEARANCE_M)
                        .max(top_of_target + 0.03);
                    // A carried stack is taller: clear its top too.
                    let carried_above = stack_height_above(&blocks, mv.block);
                    self.travel_z += 2.0 * BLOCK_HALF_M * carried_above as f32;
                    self.riders = carried_above;
                    self.last_a = [0.0; 3];
                    self.next(Phase::Carry);
                }
                [a[0], a[1], a[2], -1.0]
            }
            Phase::Carry => {
                let t = self.resolved_target;
                // The block hangs slightly off the grip point: aim the block, not the hand.
                let offset = [b[0] - grip[0], b[1] - grip[1], b[2] - grip[2]];
                let xy_err = dist_xy(b, t);
                let settled = dist3(hand_target, grip) < 0.004 && hand_step < 0.003;
                self.descending |= xy_err < 0.004 && settled && self.phase_steps > 2;
                let a = if self.descending {
                    let to = [t[0] - offset[0], t[1] - offset[1], t[2] - offset[2] + 0.002];
                    let mut a = toward(to, 1.0);
                    // Gently at the end: a block that hits its support, or is pressed into it,
                    // tips when let go.
                    let left = b[2] - t[2];
                    let cap = if left < 0.02 { 0.35 } else { 1.0 };
                    a[2] = a[2].max(-cap);
                    a
                } else {
                    let mut a = toward([t[0] - offset[0], t[1] - offset[1], self.travel_z], 1.0);
                    let g = gate(self.travel_z);
                    a[0] *= g;
                    a[1] *= g;
                    a
                };
                // Placed; or the block met something and is sliding up between the fingers.
                let blocked = self.descending && b[2] - grip[2] > 0.012;
                if (b[2] - t[2] < 0.004 && xy_err < 0.005) || blocked || self.phase_steps > 70 {
                    self.next(Phase::Release);
                }
                let a = self.carry_limit(a);
                [a[0], a[1], a[2], -1.0]
            }
            Phase::Release => {
                if self.phase_steps >= 2 {
                    self.current += 1;
                    self.next(Phase::Approach);
                }
                [
                    0.0,
                    0.0,
                    if self.phase_steps >= 2 { 0.6 } else { 0.0 },
                    open_to(APPROACH_OPENING_M + 0.004),
                ]
            }
        }
    }

    /// Carrying a stack, horizontal motion is capped and ramped so a single rider stays on;
    /// a taller load has a higher centre of mass and topples at a lower acceleration.
    fn carry_limit(&mut self, mut a: [f32; 3]) -> [f32; 3] {
        if self.riders > 0 {
            let n = (a[0] * a[0] + a[1] * a[1]).sqrt();
            if n > self.carry_max {
                a[0] *= self.carry_max / n;
                a[1] *= self.carry_max / n;
            }
            // Vertically too: braking harder than gravity at the top of the lift throws a
            // rider off.
            a[2] = a[2].clamp(-self.carry_max, self.carry_max);
            for i in 0..3 {
                a[i] = a[i].clamp(
                    self.last_a[i] - self.carry_ramp,
                    self.last_a[i] + self.carry_ramp,
                );
            }
        }
        self.last_a = a;
        a
    }

    fn next(&mut self, phase: Phase) {
        self.phase = phase;
        self.descending = false;
        self.phase_steps = 0;
    }

    /// A move's target, with relative targets ("on top of block k, where it is now") resolved.
    fn resolve_target(&self, mv: &Move, blocks: &[[f32; 3]]) -> [f32; 3] {
        match mv.target {
            Target::At(p) => p,
            Target::Onto(k) => {
                let onto = blocks[k];
                [onto[0], onto[1], onto[2] + 2.0 * BLOCK_HALF_M]
            }
        }
    }
}

/// How many blocks stand on `b`, one on another (a carried stack's extra height).
fn stack_height_above(blocks: &[[f32; 3]], b: usize) -> usize {
    let mut count = 0;
    let mut cur = blocks[b];
    loop {
        let next = blocks.iter().find(|p| goals::above(**p, cur));
        match next {
            Some(p) => {
                count += 1;
                cur = *p;
                if count > blocks.len() {
                    return count;
                }
            }
            None => return count,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::goals::{sample_class, semantic_achieved, SemanticClass};
    use crate::sim::world::{ResetKind, WorldConfig};

    fn build(class: SemanticClass, strategy: Strategy, seed: u64) -> bool {
        let config = WorldConfig::default();
        let layout = GoalLayout::new(config.n_blocks).unwrap();
        let goal = sample_class(layout, class, &mut Rng::new(seed), 1).remove(0);
        let mut world = World::new(&config, ResetKind::Semantic, seed).unwrap();
        let moves = plan(
            layout,
            &goal,
            &world.block_positions(),
            strategy,
            &mut Rng::new(seed),
        )
        .unwrap();
        let mut builder = Builder::new(moves);
        for _ in 0..200 {
            let a = builder.act(&world);
            world.step(a);
        }
        semantic_achieved(layout, &world.block_positions()) == goal
    }

    #[test]
    fn bottom_up_builds_a_pyramid_and_a_five_stack() {
        assert!(build(SemanticClass::P3, Strategy::BottomUp, 1));
        assert!(build(SemanticClass::S5, Strategy::BottomUp, 2));
        assert!(build(SemanticClass::C3, Strategy::BottomUp, 3));
    }

    #[test]
    fn plans_realise_the_goal_exactly_with_margins() {
        let layout = GoalLayout::new(5).unwrap();
        let config = WorldConfig::default();
        for class in SemanticClass::ALL {
            for seed in 0..4 {
                let goal = sample_class(layout, class, &mut Rng::new(seed), 1).remove(0);
                let world = World::new(&config, ResetKind::Semantic, 100 + seed).unwrap();
                let start = world.block_positions();
                let moves = plan(
                    layout,
                    &goal,
                    &start,
                    Strategy::BottomUp,
                    &mut Rng::new(seed),
                )
                .unwrap();
                let mut end = start.clone();
                for m in &moves {
                    let Target::At(p) = m.target else {
                        panic!("bottom-up moves are absolute")
                    };
                    end[m.block] = p;
                }
                assert_eq!(
                    semantic_achieved(layout, &end),
                    goal,
                    "{} seed {seed}",
                    class.name()
                );
            }
        }
    }

    #[test]
    fn top_first_orders_a_stack_from_the_top() {
        let layout = GoalLayout::new(5).unwrap();
        let goal = sample_class(layout, SemanticClass::S4, &mut Rng::new(5), 1).remove(0);
        let world = World::new(&WorldConfig::default(), ResetKind::Semantic, 5).unwrap();
        let moves = plan(
            layout,
            &goal,
            &world.block_positions(),
            Strategy::TopFirst,
            &mut Rng::new(5),
        )
        .unwrap();
        // a onto b, then (a, b) onto c, then (a, b, c) onto d: three relative moves (after the
        // base's own move, if it has to make room).
        let onto: Vec<&Move> = moves
            .iter()
            .filter(|m| matches!(m.target, Target::Onto(_)))
            .collect();
        assert_eq!(onto.len(), 3);
        assert_eq!(moves.len() - onto.len(), usize::from(moves.len() == 4));
    }

    #[test]
    fn inconsistent_goal_is_refused() {
        let layout = GoalLayout::new(3).unwrap();
        let mut goal = vec![-1.0; layout.semantic_len()];
        goal[layout.above_index(0, 1)] = 1.0; // above without close
        let err = plan(
            layout,
            &goal,
            &[[1.2, 0.7, 0.425], [1.3, 0.7, 0.425], [1.4, 0.7, 0.425]],
            Strategy::BottomUp,
            &mut Rng::new(0),
        );
        assert!(matches!(err, Err(PlanError::Inconsistent { .. })));
    }
}
