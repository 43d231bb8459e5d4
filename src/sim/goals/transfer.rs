//! Transfer scenarios: which semantic configurations are held out of training
//! (docs/goals.md#transfer-scenarios).
//!
//! A held-out configuration is never trained on: a training episode whose achieved
//! configuration is held out at any step is dropped from the replay buffer, the normalisers and
//! goal discovery. [`is_held_out`] is the test those filters use.

use super::classes::AboveGraph;
use super::{classify_semantic, goal_mask, GoalError, GoalLayout, SemanticClass};
use std::fmt;
use std::str::FromStr;

/// The training runs of the transfer study.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "kebab-case")]
pub enum TransferScenario {
    /// Nothing held out (ordinary training).
    None,
    /// The paper's scenario 1: the full goals of S2&S2, S2&S3 and P3&S2 are held out.
    Combinations,
    /// The paper's scenarios 2 and 3, trained in one run: every configuration whose above
    /// entries contain a pyramid pattern or a 3-stack chain is held out.
    PyramidsAndStacks,
}

impl TransferScenario {
    /// All scenarios, `None` first.
    pub const ALL: [TransferScenario; 3] = [
        TransferScenario::None,
        TransferScenario::Combinations,
        TransferScenario::PyramidsAndStacks,
    ];

    /// The name: `"none"`, `"combinations"` or `"pyramids-and-stacks"`.
    pub fn as_str(&self) -> &'static str {
        match self {
            TransferScenario::None => "none",
            TransferScenario::Combinations => "combinations",
            TransferScenario::PyramidsAndStacks => "pyramids-and-stacks",
        }
    }

    /// The paper's scenario numbers this run covers: none, `[1]`, or `[2, 3]`.
    pub fn paper_scenarios(&self) -> &'static [u8] {
        match self {
            TransferScenario::None => &[],
            TransferScenario::Combinations => &[1],
            TransferScenario::PyramidsAndStacks => &[2, 3],
        }
    }

    /// The run that covers the paper's scenario `number` (1, 2 or 3; 0 gives `None`).
    pub fn from_paper_scenario(number: u8) -> Option<Self> {
        match number {
            0 => Some(TransferScenario::None),
            1 => Some(TransferScenario::Combinations),
            2 | 3 => Some(TransferScenario::PyramidsAndStacks),
            _ => Option::None,
        }
    }
}

impl fmt::Display for TransferScenario {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for TransferScenario {
    type Err = GoalError;

    /// Parses [`TransferScenario::as_str`] names, or a paper scenario number `"0"`..`"3"`
    /// (`"2"` and `"3"` both give [`TransferScenario::PyramidsAndStacks`]).
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let by_name = TransferScenario::ALL.into_iter().find(|t| t.as_str() == s);
        let by_number = || s.parse::<u8>().ok().and_then(Self::from_paper_scenario);
        by_name
            .or_else(by_number)
            .ok_or_else(|| GoalError::UnknownScenario {
                name: s.to_string(),
            })
    }
}

/// Whether the above entries of `config` contain a pyramid pattern: some block directly above
/// two distinct blocks. Close entries are ignored.
///
/// Panics if `config.len() != layout.semantic_len()`.
pub fn has_pyramid_pattern(layout: GoalLayout, config: &[f32]) -> bool {
    assert_eq!(config.len(), layout.semantic_len(), "semantic goal length");
    let g = AboveGraph::new(layout, goal_mask(config));
    g.out[..layout.n_blocks].iter().any(|o| o.count_ones() >= 2)
}

/// Whether the above entries of `config` contain a 3-stack chain: `a` above `b` and `b` above
/// `c` for distinct `a`, `b`, `c` (so any stack of 3 or more). Close entries are ignored.
///
/// Panics if `config.len() != layout.semantic_len()`.
pub fn has_stack3_pattern(layout: GoalLayout, config: &[f32]) -> bool {
    assert_eq!(config.len(), layout.semantic_len(), "semantic goal length");
    let g = AboveGraph::new(layout, goal_mask(config));
    (0..layout.n_blocks).any(|a| {
        (0..layout.n_blocks)
            .filter(|&b| g.out[a] & (1 << b) != 0)
            .any(|b| g.out[b] & !(1 << a) != 0)
    })
}

/// Whether semantic configuration `config` is held out of training under `scenario`.
///
/// - [`TransferScenario::None`]: never (for any vector, of either goal kind).
/// - [`TransferScenario::Combinations`]: exactly the full goals of S2&S2, S2&S3 and P3&S2
///   ([`classify_semantic`]).
/// - [`TransferScenario::PyramidsAndStacks`]: every configuration whose above entries contain
///   a pyramid pattern ([`has_pyramid_pattern`]) or a 3-stack chain ([`has_stack3_pattern`]),
///   whatever the close entries say: this holds out P3, P3&S2, S3, S2&S3, S4 and S5 goals and
///   every configuration that contains one of those patterns.
///
/// Panics, for the two holding-out scenarios, if `config.len() != layout.semantic_len()`.
pub fn is_held_out(scenario: TransferScenario, layout: GoalLayout, config: &[f32]) -> bool {
    match scenario {
        TransferScenario::None => false,
        TransferScenario::Combinations => {
            assert_eq!(config.len(), layout.semantic_len(), "semantic goal length");
            matches!(
                classify_semantic(layout, config),
                Some(SemanticClass::S2S2 | SemanticClass::S2S3 | SemanticClass::P3S2)
            )
        }
        TransferScenario::PyramidsAndStacks => {
            has_pyramid_pattern(layout, config) || has_stack3_pattern(layout, config)
        }
    }
}

/// The test classes of the paper's scenario `number`: 1 gives S2&S2, S2&S3, P3&S2; 2 gives
/// P3, P3&S2; 3 gives S3; anything else nothing.
pub fn paper_test_classes(number: u8) -> &'static [SemanticClass] {
    match number {
        1 => &[
            SemanticClass::S2S2,
            SemanticClass::S2S3,
            SemanticClass::P3S2,
        ],
        2 => &[SemanticClass::P3, SemanticClass::P3S2],
        3 => &[SemanticClass::S3],
        _ => &[],
    }
}

/// The held-out test classes of a run that exist for `layout`, in [`SemanticClass::ALL`]
/// order, each once: Combinations gives S2&S2, S2&S3, P3&S2; PyramidsAndStacks gives S3, P3,
/// P3&S2; None gives nothing. Classes needing more blocks than the layout has are left out.
pub fn scenario_test_classes(scenario: TransferScenario, layout: GoalLayout) -> Vec<SemanticClass> {
    let wanted: Vec<SemanticClass> = scenario
        .paper_scenarios()
        .iter()
        .flat_map(|&k| paper_test_classes(k).iter().copied())
        .collect();
    SemanticClass::ALL
        .into_iter()
        .filter(|c| wanted.contains(c) && c.blocks_needed() <= layout.n_blocks)
        .collect()
}
