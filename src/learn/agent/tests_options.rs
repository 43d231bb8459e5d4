//! The settings of docs/learning.md on every architecture: RN's and DS's stacked MLP and
//! Flat's third hidden layer (their parameter counts worked out by hand, their backward passes
//! against finite differences, RN's permutation symmetry), all 15 block features on the edges,
//! node width 3x, continuous goals, and the parameter table. IN's shared wiring has its own
//! tests (`tests_in_shared.rs`); its counts are here.

use super::nets::{layouts, table_rows, table_settings, table_variants, Uses};
use super::tests::check_permutation_symmetry_in;
use super::tests_in_ds::{actor_head, att, check_backward, lin, mlp2, q_head};
use super::*;
use crate::learn::nn::Layout;
use crate::sim::goals::GoalKind;
use crate::sim::rng::Rng;

/// `d` with RN's and DS's stacked MLP.
fn stacked(d: Dims) -> Dims {
    Dims {
        stacked_mlp: true,
        ..d
    }
}

/// `d` with Flat's third hidden layer.
fn flat3(d: Dims) -> Dims {
    Dims {
        flat_hidden_layers: 3,
        ..d
    }
}

/// `d` with IN's shared wiring.
pub(super) fn shared(d: Dims) -> Dims {
    Dims {
        in_wiring: InWiring::Shared,
        ..d
    }
}

/// The paper's agents on `d`'s widths: RN and DS stacked, Flat with 2 hidden layers, IN
/// shared.
fn papers_agents(d: Dims) -> Dims {
    shared(stacked(d))
}

/// The paper's semantic widths: all 15 block features on the edges, node width 3x.
fn paper(d: Dims) -> Dims {
    Dims {
        edge_features: EdgeFeatures::All,
        node_factor: 3,
        ..d
    }
}

/// (actor, critic) parameter counts by hand for any `Dims`; `sum` drops the attention.
fn by_hand(arch: Arch, d: Dims, sum: bool) -> (usize, usize) {
    let a = |h: usize| if sum { 0 } else { att(h) };
    // The stacked edge or node MLP, Linear(h, 256) - ReLU - Linear(256, h).
    let stack = |h: usize| if d.stacked_mlp { mlp2(h, h) } else { 0 };
    let nf = d.node_factor;
    // Edge input besides the globals: edge goal, both blocks' features. IN's shared wiring puts
    // both blocks' coordinates on a continuous edge.
    let both =
        arch == Arch::In && d.in_wiring == InWiring::Shared && d.goal_kind == GoalKind::Continuous;
    let edge_goal = if both {
        2 * d.edge_goal()
    } else {
        d.edge_goal()
    };
    let local = edge_goal + 2 * d.edge_features.per_block();
    match arch {
        Arch::Flat => {
            let inp = d.obs() + d.goal();
            let extra = d.flat_hidden_layers - 1; // hidden Linear(256, 256) layers
            (
                lin(inp, HIDDEN) + extra * lin(HIDDEN, HIDDEN) + 2 * lin(HIDDEN, DIM_ACT),
                2 * (lin(inp + DIM_ACT, HIDDEN) + extra * lin(HIDDEN, HIDDEN) + lin(HIDDEN, 1)),
            )
        }
        Arch::Rn => {
            let (ein_a, ein_c) = (DIM_BODY + local, DIM_BODY + DIM_ACT + local);
            let eout = 3 * ein_a;
            (
                mlp2(ein_a, eout) + stack(eout) + a(eout) + actor_head(eout),
                mlp2(ein_c, eout) + stack(eout) + a(eout) + 2 * q_head(eout),
            )
        }
        Arch::Gn | Arch::In => {
            let (ein_a, ein_c) = if arch == Arch::Gn {
                (DIM_BODY + local, DIM_BODY + DIM_ACT + local)
            } else {
                (local, local)
            };
            let eout = 3 * ein_a;
            let nin_a = DIM_BODY + DIM_OBJ + eout;
            let nin_c = DIM_ACT + nin_a;
            let (na, nc) = (nf * nin_a, nf * nin_c);
            // The shared wiring's actor has no edge stage: it reads the critic's.
            let actor_edges = if arch == Arch::In && d.in_wiring == InWiring::Shared {
                0
            } else {
                mlp2(ein_a, eout) + a(eout)
            };
            (
                actor_edges + mlp2(nin_a, na) + a(na) + actor_head(na),
                mlp2(ein_c, eout) + a(eout) + 2 * mlp2(nin_c, nc) + a(nc) + 2 * q_head(nc),
            )
        }
        Arch::Ds => {
            let nin_a = DIM_BODY + DIM_OBJ + d.block_goal();
            let nin_c = DIM_ACT + nin_a;
            let (na, nc) = (nf * nin_a, nf * nin_c);
            (
                mlp2(nin_a, na) + stack(na) + a(na) + actor_head(na),
                2 * (mlp2(nin_c, nc) + stack(nc)) + a(nc) + 2 * q_head(nc),
            )
        }
    }
}

#[test]
fn stacked_mlp_and_flat_layer_parameter_counts_by_hand() {
    let d = Dims::default();
    let counts = |a: Arch, d: Dims| AnySac::new(a, d, SacConfig::default(), 0).param_counts();
    // 5 blocks, semantic goals, positions on the edges, node width 2x, attention:
    // Flat, 3 hidden layers: one more Linear(256, 256), 256*256+256 = 65,792, in the actor and
    //   in each Q: actor 97,544 + 65,792 = 163,336; critic 193,538 + 2*65,792 = 325,122.
    // RN stacked: the stacked edge MLP on the 54-wide edges, 54*256+256 + 256*54+54 = 27,958,
    //   in the actor and once in the critic (shared by the twin Qs):
    //   actor 46,758 + 27,958 = 74,716; critic 60,320 + 27,958 = 88,278.
    // DS stacked: the stacked node MLP, actor on 74-wide nodes 74*256+256 + 256*74+74 =
    //   38,218, critic on 82-wide nodes 82*256+256 + 256*82+82 = 42,322 in each of the two
    //   copies: actor 72,202 + 38,218 = 110,420; critic 133,886 + 2*42,322 = 218,530.
    assert_eq!(counts(Arch::Flat, flat3(d)), (163_336, 325_122));
    assert_eq!(counts(Arch::Rn, stacked(d)), (74_716, 88_278));
    assert_eq!(counts(Arch::Ds, stacked(d)), (110_420, 218_530));
    // Each setting is one architecture's: the stacked MLP leaves Flat, GN and IN as they are,
    // the third layer the graph networks.
    let plain = |a: Arch| counts(a, d);
    assert_eq!(counts(Arch::Flat, stacked(d)), plain(Arch::Flat));
    for arch in [Arch::Gn, Arch::In] {
        assert_eq!(counts(arch, stacked(d)), plain(arch), "{arch:?}");
    }
    for arch in [Arch::Rn, Arch::Gn, Arch::In, Arch::Ds] {
        assert_eq!(counts(arch, flat3(d)), plain(arch), "{arch:?}");
    }
    for arch in Arch::ALL {
        for v in [stacked(d), flat3(d), stacked(flat3(d))] {
            assert_eq!(counts(arch, v), by_hand(arch, v, false), "{arch:?} {v:?}");
        }
    }
}

#[test]
fn in_shared_parameter_counts_by_hand() {
    let counts = |d: Dims| AnySac::new(Arch::In, d, SacConfig::default(), 0).param_counts();
    // Semantic goals, positions, 2x: the actor is IN's without its edge stage, mp 8,472 and
    //   edge_att 2,400: 115,066 - 10,872 = 104,194; the critic is IN's, 193,670.
    assert_eq!(counts(shared(Dims::default())), (104_194, 193_670));
    // Continuous goals, positions, 2x: edges [g - ag of block i (3), of block j (3), pos_i,
    //   pos_j], 12 values; mp 12*256+256 + 256*36+36 = 12,580, edge_att 4*(36*36+36) = 5,328.
    //   Actor nodes 10 + 15 + 36 = 61: phi 61*256+256 + 256*122+122 = 47,226, node_att
    //   4*(122*122+122) = 60,024, rho 122*256+256 + 2*(256*4+4) = 33,544; total 140,794.
    //   Critic nodes 65: 2 phi 2*(65*256+256 + 256*130+130) = 100,612, node_att
    //   4*(130*130+130) = 68,120, 2 rho 2*(130*256+256 + 256+1) = 67,586, and the edge
    //   stage; total 254,226.
    assert_eq!(counts(shared(Dims::continuous(5))), (140_794, 254_226));
    // The separate wiring is today's IN (continuous: block i's 3 coordinates on an edge).
    assert_eq!(counts(Dims::default()), (115_066, 193_670));
    for base in table_settings() {
        for d in [shared(base), base] {
            assert_eq!(counts(d), by_hand(Arch::In, d, false), "{d:?}");
        }
    }
}

#[test]
fn stacked_and_flat_parameter_names_are_readable() {
    let d = flat3(stacked(Dims::default()));
    let names = |l: &Layout| -> Vec<String> {
        l.params
            .iter()
            .map(|p| p.name.clone())
            .filter(|n| n.ends_with(".weight"))
            .collect()
    };
    let w = |s: &[&str]| -> Vec<String> { s.iter().map(|n| format!("{n}.weight")).collect() };
    assert_eq!(
        names(RnActor::new(d).layout()),
        w(&[
            "mp.l1",
            "mp.l2",
            "mp_stack.l1",
            "mp_stack.l2",
            "edge_att.q",
            "edge_att.k",
            "edge_att.v",
            "edge_att.dense",
            "rho.l1",
            "rho.mean",
            "rho.log_std"
        ])
    );
    let rn_critic = names(RnCritic::new(d).layout());
    assert_eq!(
        rn_critic[..4],
        w(&["mp.l1", "mp.l2", "mp_stack.l1", "mp_stack.l2"])
    );
    assert_eq!(
        names(DsActor::new(d).layout())[..4],
        w(&["phi.l1", "phi.l2", "phi_stack.l1", "phi_stack.l2"])
    );
    assert_eq!(
        names(DsCritic::new(d).layout())[..8],
        w(&[
            "phi1.l1",
            "phi1.l2",
            "phi1_stack.l1",
            "phi1_stack.l2",
            "phi2.l1",
            "phi2.l2",
            "phi2_stack.l1",
            "phi2_stack.l2"
        ])
    );
    assert_eq!(
        names(FlatActor::new(d).layout()),
        w(&["l1", "l2", "l3", "mean", "log_std"])
    );
    assert_eq!(
        names(FlatCritic::new(d).layout()),
        w(&["q1.0", "q1.2", "q1.4", "q1.6", "q2.0", "q2.2", "q2.4", "q2.6"])
    );
}

#[test]
fn settings_an_architecture_ignores_leave_its_networks_unchanged() {
    // What the parameter table's `-` claims.
    for arch in Arch::ALL {
        let u = Uses::of(arch);
        for d in table_settings() {
            let base = layouts(arch, d, Pooling::Attention);
            let mut variants = Vec::new();
            if !u.edge_features {
                let other = match d.edge_features {
                    EdgeFeatures::Positions => EdgeFeatures::All,
                    EdgeFeatures::All => EdgeFeatures::Positions,
                };
                variants.push((
                    Dims {
                        edge_features: other,
                        ..d
                    },
                    Pooling::Attention,
                ));
            }
            if !u.node_factor {
                let nf = 5 - d.node_factor; // 2 <-> 3
                variants.push((
                    Dims {
                        node_factor: nf,
                        ..d
                    },
                    Pooling::Attention,
                ));
            }
            if !u.pooling {
                variants.push((d, Pooling::Sum));
            }
            if !u.stacked_mlp {
                variants.push((stacked(d), Pooling::Attention));
            }
            if !u.flat_hidden_layers {
                variants.push((flat3(d), Pooling::Attention));
            }
            if !u.in_wiring {
                variants.push((shared(d), Pooling::Attention));
            }
            for (v, pooling) in variants {
                assert_eq!(
                    layouts(arch, v, pooling),
                    base,
                    "{arch:?} {v:?} {pooling:?}"
                );
            }
        }
    }
}

#[test]
fn parameter_table_counts_match_the_layout_by_hand() {
    let rows = table_rows();
    for &(arch, d, pooling) in &rows {
        let got = nets::param_counts(arch, d, pooling);
        assert_eq!(
            got,
            by_hand(arch, d, pooling == Pooling::Sum),
            "{arch:?} {d:?} {pooling:?}"
        );
    }
    // Every architecture appears under every setting, pooling and variant at least once (a
    // repeat only where the architecture ignores the difference).
    for arch in Arch::ALL {
        for base in table_settings() {
            for pooling in [Pooling::Attention, Pooling::Sum] {
                for d in table_variants(base) {
                    let want = nets::param_counts(arch, d, pooling);
                    assert!(
                        rows.iter()
                            .any(|&(a, rd, rp)| a == arch && nets::param_counts(a, rd, rp) == want),
                        "{arch:?} {d:?} {pooling:?}"
                    );
                }
            }
        }
    }
    let table = parameter_table();
    println!("{table}");
    assert_eq!(
        table.lines().filter(|l| l.starts_with("| ")).count(),
        rows.len() + 2
    );
    // The PyTorch peer's counts, and the paper's agents at its semantic widths.
    for line in [
        "| flat | semantic | - | - | - | - | 2 | - | 97,544 | 193,538 |",
        "| rn | semantic | positions | - | attention | no | - | - | 46,758 | 60,320 |",
        "| gn | semantic | positions | 2x | attention | - | - | - | 234,956 | 356,884 |",
        "| in | semantic | positions | 2x | attention | - | - | shared | 104,194 | 193,670 |",
        "| flat | semantic | - | - | - | - | 3 | - | 163,336 | 325,122 |",
        "| rn | semantic | positions | - | attention | yes | - | - | 74,716 | 88,278 |",
        "| ds | semantic | - | 2x | attention | yes | - | - | 110,420 | 218,530 |",
    ] {
        assert!(table.contains(line), "{line}\n{table}");
    }
}

#[test]
fn the_parameter_table_in_the_docs_is_the_printed_one() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/learning.md");
    let docs = std::fs::read_to_string(path).unwrap();
    assert!(
        docs.contains(&parameter_table()),
        "docs/learning.md#parameter-counts: paste `autotelic nets`:\n{}",
        parameter_table()
    );
}

#[test]
fn stacked_and_flat_backward_matches_finite_differences() {
    let d = stacked(flat3(Dims::default()));
    check_backward("flat 3 layers", FlatActor::new(d), FlatCritic::new(d));
    check_backward("rn stacked", RnActor::new(d), RnCritic::new(d));
    check_backward("ds stacked", DsActor::new(d), DsCritic::new(d));
    let s = Pooling::Sum;
    check_backward(
        "rn stacked sum",
        RnActor::with_pooling(d, s),
        RnCritic::with_pooling(d, s),
    );
    check_backward(
        "ds stacked sum",
        DsActor::with_pooling(d, s),
        DsCritic::with_pooling(d, s),
    );
}

/// Finite-difference checks of every architecture built from `d`.
fn check_backward_all(label: &str, d: Dims) {
    check_backward(
        &format!("flat {label}"),
        FlatActor::new(d),
        FlatCritic::new(d),
    );
    check_backward(&format!("rn {label}"), RnActor::new(d), RnCritic::new(d));
    check_backward(&format!("gn {label}"), GnActor::new(d), GnCritic::new(d));
    let label_in = format!("in {} {label}", d.in_wiring.name());
    match d.in_wiring {
        InWiring::Shared => {
            check_backward(&label_in, InSharedActor::new(d), GnCritic::interaction(d))
        }
        InWiring::Separate => {
            check_backward(&label_in, GnActor::interaction(d), GnCritic::interaction(d))
        }
    }
    check_backward(&format!("ds {label}"), DsActor::new(d), DsCritic::new(d));
}

#[test]
fn paper_widths_backward_matches_finite_differences() {
    check_backward_all(
        "all-15 3x, the paper's agents",
        papers_agents(paper(Dims::semantic(5))),
    );
}

#[test]
fn continuous_goals_backward_matches_finite_differences() {
    check_backward_all("continuous", Dims::continuous(5));
    check_backward_all(
        "continuous all-15 3x, the paper's agents",
        papers_agents(paper(Dims::continuous(5))),
    );
    check_backward_all(
        "continuous, the paper's agents",
        papers_agents(Dims::continuous(5)),
    );
}

#[test]
fn stacked_rn_is_invariant_to_relabelling_blocks() {
    let d = stacked(Dims::default());
    for pooling in [Pooling::Attention, Pooling::Sum] {
        check_permutation_symmetry_in(d, Arch::Rn, pooling, false);
    }
}

#[test]
fn paper_widths_keep_the_graph_networks_invariant() {
    let d = papers_agents(paper(Dims::default()));
    for arch in [Arch::Rn, Arch::Gn, Arch::In] {
        check_permutation_symmetry_in(d, arch, Pooling::Attention, false);
    }
    check_permutation_symmetry_in(d, Arch::Ds, Pooling::Attention, true);
}

#[test]
fn every_setting_of_every_architecture_updates() {
    // Every arch x goal kind x edge input x node width x variant x pooling: one SAC update on
    // a random batch, finite losses, the networks of the parameter table. The two variants
    // toggle every architecture's own setting: the paper's agents (RN and DS stacked, Flat
    // with 2 hidden layers, IN shared), and the others (single MLPs, 3 layers, separate).
    let batch = 4;
    let mut cases = 0;
    for arch in Arch::ALL {
        for kind in GoalKind::ALL {
            for edge_features in [EdgeFeatures::Positions, EdgeFeatures::All] {
                for node_factor in [2, 3] {
                    for (stacked_mlp, flat_hidden_layers, in_wiring) in
                        [(true, 2, InWiring::Shared), (false, 3, InWiring::Separate)]
                    {
                        for pooling in [Pooling::Attention, Pooling::Sum] {
                            let base = match kind {
                                GoalKind::Semantic => Dims::semantic(5),
                                GoalKind::Continuous => Dims::continuous(5),
                            };
                            let d = Dims {
                                edge_features,
                                node_factor,
                                stacked_mlp,
                                flat_hidden_layers,
                                in_wiring,
                                ..base
                            };
                            let mut rng = Rng::new(cases);
                            let b = random_batch(d, batch, &mut rng);
                            let eps: Vec<f32> =
                                (0..batch * DIM_ACT).map(|_| rng.normal_f32()).collect();
                            let mut sac =
                                AnySac::with_pooling(arch, d, pooling, SacConfig::default(), 7);
                            assert_eq!(sac.param_counts(), nets::param_counts(arch, d, pooling));
                            assert_eq!(
                                sac.param_counts(),
                                by_hand(arch, d, pooling == Pooling::Sum)
                            );
                            let s = sac.update(&b.view(), &eps, &eps);
                            assert!(
                                s.critic_loss.is_finite() && s.policy_loss.is_finite(),
                                "{arch:?} {d:?} {pooling:?}: {s:?}"
                            );
                            let (a, c, _) = sac.params();
                            assert!(a.iter().chain(c).all(|v| v.is_finite()));
                            cases += 1;
                        }
                    }
                }
            }
        }
    }
    assert_eq!(cases, 160);
}
