//! Parameter counts of every architecture under the settings of docs/learning.md: what the
//! edge network sees of each block, the node MLP's output width, the pooling, RN's and DS's
//! stacked MLP, Flat's hidden layers and IN's wiring. `autotelic nets` prints
//! [`parameter_table`].

use super::{
    Actor, Arch, Critic, Dims, DsActor, DsCritic, EdgeFeatures, FlatActor, FlatCritic, GnActor,
    GnCritic, InSharedActor, InWiring, Pooling, RnActor, RnCritic,
};
use crate::learn::nn::Layout;

/// The (actor, critic) parameter layouts of `arch` built from `dims`, pooling its sets with
/// `pooling`: the networks [`super::AnySac::with_pooling`] trains.
pub fn layouts(arch: Arch, dims: Dims, pooling: Pooling) -> (Layout, Layout) {
    fn of<A: Actor, C: Critic>(a: A, c: C) -> (Layout, Layout) {
        (a.layout().clone(), c.layout().clone())
    }
    match arch {
        Arch::Flat => of(FlatActor::new(dims), FlatCritic::new(dims)),
        Arch::Rn => of(
            RnActor::with_pooling(dims, pooling),
            RnCritic::with_pooling(dims, pooling),
        ),
        Arch::Gn => of(
            GnActor::with_options(dims, true, pooling),
            GnCritic::with_options(dims, true, pooling),
        ),
        Arch::In => {
            let critic = GnCritic::with_options(dims, false, pooling);
            match dims.in_wiring {
                InWiring::Shared => of(InSharedActor::with_pooling(dims, pooling), critic),
                InWiring::Separate => of(GnActor::with_options(dims, false, pooling), critic),
            }
        }
        Arch::Ds => of(
            DsActor::with_pooling(dims, pooling),
            DsCritic::with_pooling(dims, pooling),
        ),
    }
}

/// (actor, critic) parameter counts of `arch` built from `dims`, pooling its sets with
/// `pooling`; the critic is the twin-Q module (both Q networks, their shared parts once; IN's
/// shared edge stage is the critic's).
pub fn param_counts(arch: Arch, dims: Dims, pooling: Pooling) -> (usize, usize) {
    let (actor, critic) = layouts(arch, dims, pooling);
    (actor.len(), critic.len())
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
    /// [`Dims::stacked_mlp`]: RN, DS.
    pub stacked_mlp: bool,
    /// [`Dims::flat_hidden_layers`]: Flat.
    pub flat_hidden_layers: bool,
    /// [`Dims::in_wiring`]: IN.
    pub in_wiring: bool,
}

impl Uses {
    pub(crate) fn of(arch: Arch) -> Uses {
        let graph = arch != Arch::Flat;
        Uses {
            edge_features: matches!(arch, Arch::Rn | Arch::Gn | Arch::In),
            node_factor: matches!(arch, Arch::Gn | Arch::In | Arch::Ds),
            pooling: graph,
            stacked_mlp: matches!(arch, Arch::Rn | Arch::Ds),
            flat_hidden_layers: arch == Arch::Flat,
            in_wiring: arch == Arch::In,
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

/// The variants of every setting of the table (stacked MLP, Flat's layers, IN's wiring), the
/// paper's first.
pub(crate) fn table_variants(base: Dims) -> Vec<Dims> {
    let mut out = Vec::new();
    for stacked_mlp in [true, false] {
        for flat_hidden_layers in [2, 3] {
            for in_wiring in [InWiring::Shared, InWiring::Separate] {
                out.push(Dims {
                    stacked_mlp,
                    flat_hidden_layers,
                    in_wiring,
                    ..base
                });
            }
        }
    }
    out
}

/// The table's columns before the counts.
const SETTING_COLUMNS: [&str; 8] = [
    "arch",
    "goal",
    "edge input",
    "node width",
    "pooling",
    "stacked MLP",
    "flat layers",
    "IN wiring",
];

/// The table cells of a setting, `-` where the architecture does not depend on it: the
/// [`SETTING_COLUMNS`].
fn setting_cells(arch: Arch, dims: Dims, pooling: Pooling) -> [String; 8] {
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
        dash(u.stacked_mlp, if dims.stacked_mlp { "yes" } else { "no" }),
        dash(u.flat_hidden_layers, &dims.flat_hidden_layers.to_string()),
        dash(u.in_wiring, dims.in_wiring.name()),
    ]
}

/// Every (setting, pooling, variant, arch) of the table, without the repeats: a row whose
/// setting differs from an earlier one only where the architecture does not look is left out.
pub(crate) fn table_rows() -> Vec<(Arch, Dims, Pooling)> {
    let mut rows = Vec::new();
    let mut seen: Vec<[String; 8]> = Vec::new();
    for base in table_settings() {
        for pooling in [Pooling::Attention, Pooling::Sum] {
            for dims in table_variants(base) {
                for arch in Arch::ALL {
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
/// with positions and 2x; each pooling with attention or a sum, RN and DS with and without the
/// stacked MLP, Flat with 2 or 3 hidden layers, IN in either wiring. A `-` marks a setting the
/// architecture does not depend on; such repeats are printed once.
pub fn parameter_table() -> String {
    let header: Vec<&str> = SETTING_COLUMNS
        .iter()
        .copied()
        .chain(["actor params", "critic params"])
        .collect();
    let n = SETTING_COLUMNS.len();
    let mut lines = vec![
        "Actor and critic (twin Q networks, their shared parts once) parameter counts, 5 blocks."
            .to_string(),
        "A `-`: the architecture does not depend on that setting. The paper's agents: RN and DS"
            .to_string(),
        "stacked, Flat with 2 hidden layers, IN shared (its edge stage counted in the critic)."
            .to_string(),
        String::new(),
        format!("| {} |", header.join(" | ")),
        format!(
            "| {} |",
            (0..header.len())
                .map(|i| if i >= n { "---:" } else { "---" })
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
