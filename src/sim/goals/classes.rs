//! The semantic evaluation classes (docs/goals.md#evaluation-classes): enumeration,
//! sampling and classification.
//!
//! Every class goal is built from *structures* on distinct blocks, with every entry not set by
//! a structure at `-1`:
//!
//! - a stack `x1 / x2 / ... / xm`, listed top first: `close(x_i, x_i+1)` and
//!   `above(x_i, x_i+1)` for consecutive blocks only;
//! - a pyramid with top `c` on bases `a`, `b`: `close(a, b)`, `close(a, c)`, `close(b, c)`,
//!   `above(c, a)`, `above(c, b)`;
//!
//! or, for the close classes `C1`..`C3`, from `k` distinct close pairs and no above entry.
//! Because every other entry is `-1`, the structures of a multi-structure class are never
//! close to each other.

use super::{goal_mask, mask_goal, GoalError, GoalLayout};
use crate::sim::rng::Rng;
use std::cmp::Reverse;
use std::collections::BTreeSet;

/// The semantic evaluation classes, in the order of docs/goals.md#evaluation-classes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum SemanticClass {
    /// One close pair.
    C1,
    /// Two distinct close pairs.
    C2,
    /// Three distinct close pairs.
    C3,
    /// A stack of 2.
    S2,
    /// A stack of 3.
    S3,
    /// Two disjoint stacks of 2, not close to each other.
    S2S2,
    /// A stack of 2 and a stack of 3, not close to each other.
    S2S3,
    /// A pyramid: two bases and a top above both.
    P3,
    /// A pyramid and a stack of 2, not close to each other.
    P3S2,
    /// A stack of 4.
    S4,
    /// A stack of 5.
    S5,
}

/// One structure of a class goal.
#[derive(Clone, Copy, Debug)]
enum Part {
    /// A stack of this many blocks.
    Stack(usize),
    /// A pyramid of three blocks.
    Pyramid,
}

impl Part {
    fn blocks(self) -> usize {
        match self {
            Part::Stack(m) => m,
            Part::Pyramid => 3,
        }
    }
}

/// What a class goal consists of.
enum Shape {
    /// `k` distinct close pairs, no above entry.
    Close(usize),
    /// Disjoint structures.
    Parts(&'static [Part]),
}

impl SemanticClass {
    /// All classes in the order of docs/goals.md#evaluation-classes (C1 first, S5 last).
    pub const ALL: [SemanticClass; 11] = [
        SemanticClass::C1,
        SemanticClass::C2,
        SemanticClass::C3,
        SemanticClass::S2,
        SemanticClass::S3,
        SemanticClass::S2S2,
        SemanticClass::S2S3,
        SemanticClass::P3,
        SemanticClass::P3S2,
        SemanticClass::S4,
        SemanticClass::S5,
    ];

    /// Position in [`Self::ALL`], `0..11` (the table's row number minus one).
    pub fn index(&self) -> usize {
        *self as usize
    }

    fn shape(&self) -> Shape {
        use Part::{Pyramid, Stack};
        match self {
            SemanticClass::C1 => Shape::Close(1),
            SemanticClass::C2 => Shape::Close(2),
            SemanticClass::C3 => Shape::Close(3),
            SemanticClass::S2 => Shape::Parts(&[Stack(2)]),
            SemanticClass::S3 => Shape::Parts(&[Stack(3)]),
            SemanticClass::S2S2 => Shape::Parts(&[Stack(2), Stack(2)]),
            SemanticClass::S2S3 => Shape::Parts(&[Stack(2), Stack(3)]),
            SemanticClass::P3 => Shape::Parts(&[Pyramid]),
            SemanticClass::P3S2 => Shape::Parts(&[Pyramid, Stack(2)]),
            SemanticClass::S4 => Shape::Parts(&[Stack(4)]),
            SemanticClass::S5 => Shape::Parts(&[Stack(5)]),
        }
    }

    /// The fewest blocks a goal of this class needs: 2 for C1 and S2, 3 for C2, C3, S3 and
    /// P3, 4 for S2&S2 and S4, 5 for S2&S3, P3&S2 and S5.
    pub fn blocks_needed(&self) -> usize {
        match self.shape() {
            // k pairs need the fewest blocks m with m (m - 1) / 2 >= k.
            Shape::Close(k) => (2..).find(|m| m * (m - 1) / 2 >= k).unwrap_or(2),
            Shape::Parts(parts) => parts.iter().map(|p| p.blocks()).sum(),
        }
    }
}

// The class names as written in the paper's tables: `"C1"`, `"S2&S2"`, `"P3&S2"`, ...
crate::named_enum!(SemanticClass, "class", {
    C1 => "C1",
    C2 => "C2",
    C3 => "C3",
    S2 => "S2",
    S3 => "S3",
    S2S2 => "S2&S2",
    S2S3 => "S2&S3",
    P3 => "P3",
    P3S2 => "P3&S2",
    S4 => "S4",
    S5 => "S5",
}, error: GoalError = |s| GoalError::UnknownClass { name: s.to_string() });

/// The classes that have goals with `n_blocks` blocks, in [`SemanticClass::ALL`] order: with 3
/// blocks C1, C2, C3, S2, S3, P3; with 5 or more all eleven.
pub fn classes_for(n_blocks: usize) -> Vec<SemanticClass> {
    SemanticClass::ALL
        .into_iter()
        .filter(|c| c.blocks_needed() <= n_blocks)
        .collect()
}

fn close_bit(layout: GoalLayout, a: usize, b: usize) -> u64 {
    1u64 << layout.close_index(a, b)
}

fn above_bit(layout: GoalLayout, a: usize, b: usize) -> u64 {
    1u64 << layout.above_index(a, b)
}

/// The entries of a stack listed top first.
fn stack_mask(layout: GoalLayout, chain: &[usize]) -> u64 {
    chain.windows(2).fold(0, |m, w| {
        m | close_bit(layout, w[0], w[1]) | above_bit(layout, w[0], w[1])
    })
}

/// The entries of a pyramid with `top` on `a` and `b`.
fn pyramid_mask(layout: GoalLayout, top: usize, a: usize, b: usize) -> u64 {
    close_bit(layout, a, b)
        | close_bit(layout, a, top)
        | close_bit(layout, b, top)
        | above_bit(layout, top, a)
        | above_bit(layout, top, b)
}

/// Calls `f` on every sequence of `len` distinct blocks out of `n`, in lexicographic order.
fn for_each_arrangement(n: usize, len: usize, f: &mut impl FnMut(&[usize])) {
    fn go(
        n: usize,
        len: usize,
        seq: &mut Vec<usize>,
        used: &mut [bool],
        f: &mut impl FnMut(&[usize]),
    ) {
        if seq.len() == len {
            f(seq);
            return;
        }
        for b in 0..n {
            if !used[b] {
                used[b] = true;
                seq.push(b);
                go(n, len, seq, used, f);
                seq.pop();
                used[b] = false;
            }
        }
    }
    if len <= n {
        go(n, len, &mut Vec::with_capacity(len), &mut vec![false; n], f);
    }
}

/// The sort key of a goal mask: lexicographic order of the entries with `+1` before `-1`,
/// i.e. goals whose first `+1` entry comes earlier sort first.
fn order_key(mask: u64) -> Reverse<u64> {
    Reverse(mask.reverse_bits())
}

/// Every distinct goal mask of `class`, sorted by [`order_key`].
pub(crate) fn enumerate_masks(layout: GoalLayout, class: SemanticClass) -> Vec<u64> {
    let mut set: BTreeSet<Reverse<u64>> = BTreeSet::new();
    match class.shape() {
        Shape::Close(k) => {
            // At most 15 close entries: walk every subset and keep those of size k.
            for close in 0u64..(1u64 << layout.n_close()) {
                if close.count_ones() as usize == k {
                    set.insert(order_key(close));
                }
            }
        }
        Shape::Parts(parts) => {
            let len: usize = parts.iter().map(|p| p.blocks()).sum();
            for_each_arrangement(layout.n_blocks, len, &mut |seq| {
                let mut mask = 0u64;
                let mut at = 0;
                for part in parts {
                    let blocks = &seq[at..at + part.blocks()];
                    mask |= match part {
                        Part::Stack(_) => stack_mask(layout, blocks),
                        Part::Pyramid => pyramid_mask(layout, blocks[0], blocks[1], blocks[2]),
                    };
                    at += part.blocks();
                }
                set.insert(order_key(mask));
            });
        }
    }
    set.into_iter().map(|Reverse(r)| r.reverse_bits()).collect()
}

/// Every distinct goal of `class` for `layout`, without duplicates, in a fixed order:
/// lexicographic over the entries with `+1` before `-1` (so for C1 the pair (0, 1) comes
/// first). Empty when the class needs more blocks than the layout has.
///
/// Sizes for 5 blocks: C1 10, C2 45, C3 120, S2 20, S3 60, S2&S2 60, S2&S3 120, P3 30,
/// P3&S2 60, S4 120, S5 120.
pub fn enumerate_class(layout: GoalLayout, class: SemanticClass) -> Vec<Vec<f32>> {
    enumerate_masks(layout, class)
        .into_iter()
        .map(|m| mask_goal(layout, m))
        .collect()
}

/// `count` goals of `class`, drawn with `rng`.
///
/// The class's goals ([`enumerate_class`]) are shuffled once with [`Rng::shuffle`]. When the
/// class has at least `count` distinct goals, the first `count` of the shuffled list are
/// returned: a sample without replacement. Otherwise the shuffled list is cycled: every goal
/// once in the shuffled order, then the same order again, until `count` goals are out, so
/// every goal appears either `floor(count / size)` or one more time.
///
/// The random draws depend only on the class size, not on `count`. An empty class (one that
/// needs more blocks than the layout has) gives an empty vector and draws nothing.
pub fn sample_class(
    layout: GoalLayout,
    class: SemanticClass,
    rng: &mut Rng,
    count: usize,
) -> Vec<Vec<f32>> {
    let mut goals = enumerate_class(layout, class);
    if goals.is_empty() {
        return Vec::new();
    }
    rng.shuffle(&mut goals);
    if goals.len() >= count {
        goals.truncate(count);
        goals
    } else {
        (0..count).map(|i| goals[i % goals.len()].clone()).collect()
    }
}

/// The class of a semantic configuration, if it is exactly a goal of one of the eleven
/// classes (every entry compared by sign, all entries outside the class's structures `-1`).
/// `None` for a vector of the wrong length and for configurations outside every class (for
/// example no relation at all, four close pairs, or a stack with an extra close pair).
pub fn classify_semantic(layout: GoalLayout, goal: &[f32]) -> Option<SemanticClass> {
    if goal.len() != layout.semantic_len() {
        return None;
    }
    classify_mask(layout, goal_mask(goal))
}

/// The above relation of a configuration mask as per-block bit sets.
pub(crate) struct AboveGraph {
    /// `out[a]` has bit `b` set when "a above b" holds.
    pub out: [u8; super::MAX_BLOCKS],
    /// `inn[b]` has bit `a` set when "a above b" holds.
    pub inn: [u8; super::MAX_BLOCKS],
}

impl AboveGraph {
    pub(crate) fn new(layout: GoalLayout, mask: u64) -> Self {
        let mut g = AboveGraph {
            out: [0; super::MAX_BLOCKS],
            inn: [0; super::MAX_BLOCKS],
        };
        for e in layout.n_close()..layout.semantic_len() {
            if mask & (1u64 << e) != 0 {
                let (a, b) = layout.above_pair(e);
                g.out[a] |= 1 << b;
                g.inn[b] |= 1 << a;
            }
        }
        g
    }
}

/// Classification of a configuration mask by its structure: the above relation is split into
/// stacks and pyramids, the goal those structures imply is rebuilt, and the configuration
/// belongs to a class only when it equals that goal exactly.
fn classify_mask(layout: GoalLayout, mask: u64) -> Option<SemanticClass> {
    let n = layout.n_blocks;
    let close_mask = mask & ((1u64 << layout.n_close()) - 1);
    if close_mask == mask {
        return match close_mask.count_ones() {
            1 => Some(SemanticClass::C1),
            2 => Some(SemanticClass::C2),
            3 => Some(SemanticClass::C3),
            _ => None,
        };
    }
    let g = AboveGraph::new(layout, mask);
    let mut rebuilt = 0u64;
    let mut stacks = [0usize; super::MAX_BLOCKS];
    let mut n_stacks = 0;
    let mut n_pyramids = 0;
    for top in 0..n {
        if g.out[top] == 0 || g.inn[top] != 0 {
            continue;
        }
        match g.out[top].count_ones() {
            1 => {
                let mut chain = [0usize; super::MAX_BLOCKS];
                chain[0] = top;
                let mut len = 1;
                let mut x = top;
                while g.out[x] != 0 {
                    if g.out[x].count_ones() != 1 || len == n {
                        return None;
                    }
                    let y = g.out[x].trailing_zeros() as usize;
                    if g.inn[y] != 1 << x {
                        return None;
                    }
                    chain[len] = y;
                    len += 1;
                    x = y;
                }
                rebuilt |= stack_mask(layout, &chain[..len]);
                stacks[n_stacks] = len;
                n_stacks += 1;
            }
            2 => {
                let a = g.out[top].trailing_zeros() as usize;
                let b = (g.out[top] & !(1 << a)).trailing_zeros() as usize;
                for base in [a, b] {
                    if g.out[base] != 0 || g.inn[base] != 1 << top {
                        return None;
                    }
                }
                rebuilt |= pyramid_mask(layout, top, a, b);
                n_pyramids += 1;
            }
            _ => return None,
        }
    }
    // Cycles (no top), extra close pairs and extra above entries all show up here.
    if rebuilt != mask {
        return None;
    }
    let stacks = &mut stacks[..n_stacks];
    stacks.sort_unstable();
    match (n_pyramids, &*stacks) {
        (0, [2]) => Some(SemanticClass::S2),
        (0, [3]) => Some(SemanticClass::S3),
        (0, [2, 2]) => Some(SemanticClass::S2S2),
        (0, [2, 3]) => Some(SemanticClass::S2S3),
        (1, []) => Some(SemanticClass::P3),
        (1, [2]) => Some(SemanticClass::P3S2),
        (0, [4]) => Some(SemanticClass::S4),
        (0, [5]) => Some(SemanticClass::S5),
        _ => None,
    }
}
