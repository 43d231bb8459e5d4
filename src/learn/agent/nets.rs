//! Parameter counts of every architecture under the widths of docs/learning.md#width-settings:
//! what the edge network sees of each block, the node MLP's output width, the pooling, and the
//! matched-capacity option. `autotelic nets` prints [`parameter_table`].

use super::{
    Actor, Arch, Critic, Dims, DsActor, DsCritic, EdgeFeatures, FlatActor, FlatCritic, GnActor,
    GnCritic, Pooling, RnActor, RnCritic,
};

/// (actor, critic) parameter counts of `arch` built from `dims`, pooling its sets with
/// `pooling`; the critic is the twin-Q module (both Q networks, their shared parts once).
/// The same networks [`super::AnySac::with_pooling`] trains.
pub fn param_counts(arch: Arch, dims: Dims, pooling: Pooling) -> (usize, usize) {
    fn count<A: Actor, C: Critic>(a: A, c: C) -> (usize, usize) {
        (a.layout().len(), c.layout().len())
    }
    match arch {
        Arch::Flat => count(FlatActor::new(dims), FlatCritic::new(dims)),
        Arch::Rn => count(
            RnActor::with_pooling(dims, pooling),
            RnCritic::with_pooling(dims, pooling),
        ),
        Arch::Gn => count(
            GnActor::with_options(dims, true, pooling),
            GnCritic::with_options(dims, true, pooling),
        ),
        Arch::In => count(
            GnActor::with_options(dims, false, pooling),
            GnCritic::with_options(dims, false, pooling),
        ),
        Arch::Ds => count(
            DsActor::with_pooling(dims, pooling),
            DsCritic::with_pooling(dims, pooling),
        ),
    }
}

/// The settings an architecture's size depends on, besides the blocks and the goal kind.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Uses {
    /// [`Dims::edge_features`]: RN, GN, IN (DS's nodes always see all 15 features).
    pub edge_features: bool,
    /// [`Dims::node_factor`]: GN, IN, DS (the networks with a node MLP).
    pub node_factor: bool,
    /// [`Pooling`]: every graph network.
    pub pooling: bool,
    /// [`Dims::matched`]: Flat, RN, DS (GN and IN are the reference capacity).
    pub matched: bool,
}

impl Uses {
    pub(crate) fn of(arch: Arch) -> Uses {
        let (edge_features, node_factor, pooling, matched) = match arch {
            Arch::Flat => (false, false, false, true),
            Arch::Rn => (true, false, true, true),
            Arch::Gn | Arch::In => (true, true, true, false),
            Arch::Ds => (false, true, true, true),
        };
        Uses {
            edge_features,
            node_factor,
            pooling,
            matched,
        }
    }
}

/// The (goal, edge input, node width) settings of the table, for 5 blocks: the PyTorch peer's,
/// the paper's semantic runs, and continuous goals with the peer's widths.
pub(crate) fn table_settings() -> [Dims; 3] {
    let peer = Dims::semantic(5);
    [
        peer,
        Dims {
            edge_features: EdgeFeatures::All,
            node_factor: 3,
            ..peer
        },
        Dims::continuous(5),
    ]
}

/// The table cells of a setting, `-` where the architecture does not depend on it: arch, goal,
/// edge input, node width, pooling, matched.
fn setting_cells(arch: Arch, dims: Dims, pooling: Pooling) -> [String; 6] {
    let u = Uses::of(arch);
    let dash = |used: bool, s: &str| if used { s.to_string() } else { "-".to_string() };
    let edge = match dims.edge_features {
        EdgeFeatures::Positions => "positions",
        EdgeFeatures::All => "all 15",
    };
    [
        arch.name().to_string(),
        dims.goal_kind.name().to_string(),
        dash(u.edge_features, edge),
        dash(u.node_factor, &format!("{}x", dims.node_factor)),
        dash(u.pooling, pooling.name()),
        dash(u.matched, if dims.matched { "yes" } else { "no" }),
    ]
}

/// Every (setting, pooling, matched, arch) of the table, without the repeats: a row whose
/// setting differs from an earlier one only where the architecture does not look is left out.
pub(crate) fn table_rows() -> Vec<(Arch, Dims, Pooling)> {
    let mut rows = Vec::new();
    let mut seen: Vec<[String; 6]> = Vec::new();
    for base in table_settings() {
        for pooling in [Pooling::Attention, Pooling::Sum] {
            for matched in [false, true] {
                for arch in Arch::ALL {
                    let dims = Dims { matched, ..base };
                    let cells = setting_cells(arch, dims, pooling);
                    if !seen.contains(&cells) {
                        seen.push(cells);
                        rows.push((arch, dims, pooling));
                    }
                }
            }
        }
    }
    rows
}

/// `1234567` as `1,234,567`.
fn thousands(n: usize) -> String {
    let digits = n.to_string();
    let mut out = String::new();
    for (i, c) in digits.chars().enumerate() {
        if i > 0 && (digits.len() - i) % 3 == 0 {
            out.push(',');
        }
        out.push(c);
    }
    out
}

/// A Markdown table of every architecture's actor and critic parameter counts for 5 blocks:
/// semantic goals with block positions on the edges and node width 2x (the PyTorch peer's),
/// semantic with all 15 block features and 3x (the paper's semantic runs), continuous goals
/// with positions and 2x; each with and without matched capacity, pooling with attention or a
/// sum. A `-` marks a setting the architecture does not depend on; such repeats are printed
/// once.
pub fn parameter_table() -> String {
    let header = [
        "arch",
        "goal",
        "edge input",
        "node width",
        "pooling",
        "matched",
        "actor params",
        "critic params",
    ];
    let mut lines = vec![
        "Actor and critic (twin Q networks, their shared parts once) parameter counts, 5 blocks."
            .to_string(),
        "A `-`: the architecture does not depend on that setting.".to_string(),
        String::new(),
        format!("| {} |", header.join(" | ")),
        format!(
            "| {} |",
            header
                .iter()
                .enumerate()
                .map(|(i, _)| if i >= 6 { "---:" } else { "---" })
                .collect::<Vec<_>>()
                .join(" | ")
        ),
    ];
    for (arch, dims, pooling) in table_rows() {
        let (actor, critic) = param_counts(arch, dims, pooling);
        let mut cells = setting_cells(arch, dims, pooling).to_vec();
        cells.push(thousands(actor));
        cells.push(thousands(critic));
        lines.push(format!("| {} |", cells.join(" | ")));
    }
    lines.join("\n") + "\n"
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thousands_groups_digits() {
        assert_eq!(thousands(0), "0");
        assert_eq!(thousands(999), "999");
        assert_eq!(thousands(1000), "1,000");
        assert_eq!(thousands(234_956), "234,956");
        assert_eq!(thousands(1_234_567), "1,234,567");
    }
}
