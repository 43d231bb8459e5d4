use super::*;
use crate::sim::rng::Rng;
use std::collections::BTreeSet;

fn layout(n: usize) -> GoalLayout {
    GoalLayout::new(n).unwrap()
}

fn five() -> GoalLayout {
    layout(5)
}

/// A semantic goal with the given close pairs and above pairs true, everything else false.
fn goal_with(
    l: GoalLayout,
    close_pairs: &[(usize, usize)],
    above_pairs: &[(usize, usize)],
) -> Vec<f32> {
    let mut g = vec![ENTRY_FALSE; l.semantic_len()];
    for &(a, b) in close_pairs {
        g[l.close_index(a, b)] = ENTRY_TRUE;
    }
    for &(a, b) in above_pairs {
        g[l.above_index(a, b)] = ENTRY_TRUE;
    }
    g
}

/// Five blocks spread far apart on the table (no relation between any two).
fn spread_positions() -> Vec<[f32; 3]> {
    [
        (1.08, 0.45),
        (1.52, 0.45),
        (1.08, 1.05),
        (1.52, 1.05),
        (1.30, 1.05),
    ]
    .into_iter()
    .map(|(x, y)| [x, y, TABLE_BLOCK_Z_M])
    .collect()
}

/// The placement half-range plus rounding slack.
const R: f32 = PLACEMENT_HALF_RANGE_M + 1e-5;

fn key(goal: &[f32]) -> Vec<i8> {
    goal.iter().map(|&v| if v > 0.0 { 1 } else { -1 }).collect()
}

// ---------------------------------------------------------------- layout and indices

#[test]
fn layout_accepts_only_one_to_six_blocks() {
    for n in 0..10 {
        let r = GoalLayout::new(n);
        if (1..=6).contains(&n) {
            assert_eq!(r.unwrap().n_blocks, n);
        } else {
            assert_eq!(r.unwrap_err(), GoalError::BlockCount { n_blocks: n });
        }
    }
    let msg = GoalLayout::new(7).unwrap_err().to_string();
    assert_eq!(msg, "number of blocks 7 is outside 1..=6");
}

#[test]
fn lengths_for_five_blocks() {
    let l = five();
    assert_eq!(l.n_close(), 10);
    assert_eq!(l.n_above(), 20);
    assert_eq!(l.semantic_len(), 30);
    assert_eq!(l.continuous_len(), 15);
    assert_eq!(l.goal_len(GoalKind::Semantic), 30);
    assert_eq!(l.goal_len(GoalKind::Continuous), 15);
    assert_eq!(l.block_entry_count(), 12);
}

#[test]
fn close_index_follows_lexicographic_pairs() {
    let l = five();
    let order = [
        (0, 1),
        (0, 2),
        (0, 3),
        (0, 4),
        (1, 2),
        (1, 3),
        (1, 4),
        (2, 3),
        (2, 4),
        (3, 4),
    ];
    for (i, &(a, b)) in order.iter().enumerate() {
        assert_eq!(l.close_index(a, b), i);
        assert_eq!(l.close_index(b, a), i, "symmetric");
        assert_eq!(l.close_pair(i), (a, b));
    }
}

#[test]
fn above_index_follows_ordered_pairs() {
    let l = five();
    let mut expected = 10;
    for a in 0..5 {
        for b in 0..5 {
            if a != b {
                assert_eq!(l.above_index(a, b), expected);
                assert_eq!(l.above_pair(expected), (a, b));
                expected += 1;
            }
        }
    }
    assert_eq!(expected, 30);
    assert_eq!(l.above_index(1, 0), 14);
    assert_eq!(l.above_index(4, 3), 29);
}

#[test]
fn indices_are_bijective_for_every_layout() {
    for n in 2..=6 {
        let l = layout(n);
        let mut seen = BTreeSet::new();
        for a in 0..n {
            for b in a + 1..n {
                assert!(seen.insert(l.close_index(a, b)));
            }
        }
        assert_eq!(
            seen.iter().copied().collect::<Vec<_>>(),
            (0..l.n_close()).collect::<Vec<_>>()
        );
        for a in 0..n {
            for b in 0..n {
                if a != b {
                    assert!(seen.insert(l.above_index(a, b)));
                }
            }
        }
        assert_eq!(seen.len(), l.semantic_len());
        assert_eq!(*seen.iter().next_back().unwrap(), l.semantic_len() - 1);
    }
}

#[test]
#[should_panic]
fn close_index_rejects_a_block_with_itself() {
    five().close_index(2, 2);
}

#[test]
#[should_panic]
fn above_index_rejects_out_of_range_blocks() {
    five().above_index(0, 5);
}

#[test]
fn block_entries_are_the_entries_involving_the_block() {
    for n in 2..=6 {
        let l = layout(n);
        let all = l.block_entries_all();
        assert_eq!(all.len(), n);
        for (i, from_all) in all.iter().enumerate() {
            let entries = l.block_entries(i);
            assert_eq!(entries.len(), 3 * (n - 1));
            assert!(entries.windows(2).all(|w| w[0] < w[1]), "sorted ascending");
            assert_eq!(&entries, from_all);
            assert_eq!(entries.as_slice(), l.block_entries_ref(i));
            let mut expected: Vec<usize> = Vec::new();
            for e in 0..l.semantic_len() {
                let (a, b) = if e < l.n_close() {
                    l.close_pair(e)
                } else {
                    l.above_pair(e)
                };
                if a == i || b == i {
                    expected.push(e);
                }
            }
            assert_eq!(entries, expected);
        }
    }
    let l = five();
    assert_eq!(
        l.block_entries(0),
        vec![0, 1, 2, 3, 10, 11, 12, 13, 14, 18, 22, 26]
    );
    let close_count = l.block_entries(3).iter().filter(|&&e| e < 10).count();
    assert_eq!(close_count, 4);
}

#[test]
fn continuous_and_edge_entries() {
    let l = five();
    assert_eq!(l.continuous_entries(0), [0, 1, 2]);
    assert_eq!(l.continuous_entries(4), [12, 13, 14]);
    assert_eq!(l.entries(GoalKind::Continuous, 2), vec![6, 7, 8]);
    assert_eq!(l.entries(GoalKind::Semantic, 2), l.block_entries(2));
    assert_eq!(l.edge_entries(1, 0), [0, 14]);
    assert_eq!(l.edge_entries(0, 1), [0, 10]);
}

// ---------------------------------------------------------------- predicates

#[test]
fn close_boundary_is_strict() {
    let o = [0.0, 0.0, 0.0];
    assert!(!close(o, [0.09, 0.0, 0.0]), "exactly 0.09 is not close");
    assert!(!close(o, [0.0, 0.0, 0.09]));
    assert!(close(o, [0.0899, 0.0, 0.0]));
    assert!(close(o, [0.05, 0.05, 0.05]), "0.0866 in 3-D");
    assert!(!close(o, [0.07, 0.07, 0.0]), "0.099 in 3-D");
}

#[test]
fn above_boundaries_are_strict() {
    let b = [0.0, 0.0, 0.0];
    assert!(above([0.0, 0.0, 0.05], b));
    assert!(!above([0.0, 0.0, 0.03], b), "dz exactly 0.03");
    assert!(!above([0.0, 0.0, 0.06], b), "dz exactly 0.06");
    assert!(above([0.0, 0.0, 0.0301], b));
    assert!(above([0.0, 0.0, 0.0599], b));
    assert!(!above([0.05, 0.0, 0.05], b), "xy exactly 0.05");
    assert!(!above([0.0, 0.05, 0.05], b), "xy exactly 0.05 along y");
    assert!(above([0.0499, 0.0, 0.05], b));
    assert!(!above([0.0, 0.0, 0.10], b), "two levels up");
    assert!(!above([0.0, 0.0, -0.05], b), "below is not above");
    // On the table's real coordinates.
    let low = [1.3, 0.75, TABLE_BLOCK_Z_M];
    assert!(above([1.3, 0.75, 0.475], low));
    assert!(!above([1.3, 0.75, 0.525], low));
}

#[test]
fn close_is_symmetric_and_above_is_antisymmetric() {
    let mut rng = Rng::new(7);
    for _ in 0..20_000 {
        let mut p = || {
            [
                rng.range_f32(1.2, 1.4),
                rng.range_f32(0.65, 0.85),
                rng.range_f32(0.40, 0.56),
            ]
        };
        let (a, b) = (p(), p());
        assert_eq!(close(a, b), close(b, a));
        assert!(!(above(a, b) && above(b, a)));
        assert!(!above(a, a));
        assert!(close(a, a));
        if above(a, b) {
            assert!(
                close(a, b),
                "above implies close (0.05^2 + 0.06^2 < 0.09^2)"
            );
        }
    }
}

// ---------------------------------------------------------------- achieved goals

#[test]
fn achieved_goal_of_a_built_s3_tower_is_s3() {
    let l = five();
    let mut p = spread_positions();
    p[0] = [1.30, 0.75, 0.425];
    p[1] = [1.30, 0.75, 0.475];
    p[2] = [1.30, 0.75, 0.525];
    let g = semantic_achieved(l, &p);
    assert_eq!(g, goal_with(l, &[(0, 1), (1, 2)], &[(2, 1), (1, 0)]));
    assert_eq!(classify_semantic(l, &g), Some(SemanticClass::S3));
    let mut into = vec![0.0; 30];
    semantic_achieved_into(l, &p, &mut into);
    assert_eq!(into, g);
    assert!(g.iter().all(|&v| v == 1.0 || v == -1.0));
}

#[test]
fn achieved_goals_of_other_built_structures() {
    let l = five();
    // Pyramid: blocks 3 and 4 side by side, block 1 centred on both.
    let mut p = spread_positions();
    p[3] = [1.300, 0.75, 0.425];
    p[4] = [1.350, 0.75, 0.425];
    p[1] = [1.325, 0.75, 0.475];
    let g = semantic_achieved(l, &p);
    assert_eq!(classify_semantic(l, &g), Some(SemanticClass::P3));
    assert!(has_pyramid_pattern(l, &g));
    // Two stacks of 2 far apart.
    let mut p = spread_positions();
    p[0] = [1.10, 0.5, 0.425];
    p[3] = [1.10, 0.5, 0.475];
    p[2] = [1.45, 1.0, 0.425];
    p[4] = [1.45, 1.0, 0.475];
    assert_eq!(
        classify_semantic(l, &semantic_achieved(l, &p)),
        Some(SemanticClass::S2S2)
    );
    // Nothing related.
    let g = semantic_achieved(l, &spread_positions());
    assert!(g.iter().all(|&v| v == ENTRY_FALSE));
    assert_eq!(classify_semantic(l, &g), None);
    // Continuous achieved goal is the flat positions.
    let p = spread_positions();
    let c = continuous_achieved(&p);
    assert_eq!(c.len(), 15);
    assert_eq!(&c[3..6], &p[1]);
}

// ---------------------------------------------------------------- rewards

#[test]
fn semantic_reward_counts_satisfied_blocks() {
    let l = five();
    let nothing = goal_with(l, &[], &[]);
    let s2 = goal_with(l, &[(0, 1)], &[(0, 1)]);
    assert_eq!(semantic_reward(l, &s2, &s2), 5.0);
    assert!(success(GoalKind::Semantic, l, &s2, &s2));
    // Blocks 2, 3, 4 agree (all their entries -1 in both), blocks 0 and 1 do not.
    assert_eq!(semantic_reward(l, &s2, &nothing), 3.0);
    assert!(!success(GoalKind::Semantic, l, &s2, &nothing));
    assert_eq!(
        blocks_satisfied(GoalKind::Semantic, l, &s2, &nothing),
        vec![false, false, true, true, true]
    );
    // One wrong above entry breaks exactly the two blocks it involves.
    let mut wrong = s2.clone();
    wrong[l.above_index(3, 4)] = ENTRY_TRUE;
    assert_eq!(semantic_reward(l, &s2, &wrong), 3.0);
    assert_eq!(reward(GoalKind::Semantic, l, &s2, &wrong), 3.0);
    assert_eq!(
        blocks_satisfied(GoalKind::Semantic, l, &s2, &wrong),
        vec![true, true, true, false, false]
    );
}

#[test]
fn relabelled_partial_goals_reward_the_relabelled_blocks() {
    let l = five();
    let mut rng = Rng::new(11);
    let mut p = spread_positions();
    p[2] = [1.30, 0.75, 0.425];
    p[4] = [1.30, 0.75, 0.475];
    let achieved = semantic_achieved(l, &p);
    for _ in 0..200 {
        let mut desired = random_semantic_goal(l, &mut rng);
        assert!(validate_goal(GoalKind::Semantic, l, &desired).is_ok());
        let before = blocks_satisfied(GoalKind::Semantic, l, &achieved, &desired);
        let block = rng.index(5);
        copy_block_entries(GoalKind::Semantic, l, block, &achieved, &mut desired);
        let after = blocks_satisfied(GoalKind::Semantic, l, &achieved, &desired);
        assert!(after[block], "the relabelled block is satisfied");
        for i in 0..5 {
            assert!(
                after[i] || !before[i],
                "relabelling never breaks a satisfied block"
            );
        }
        let r = semantic_reward(l, &achieved, &desired);
        assert_eq!(r, after.iter().filter(|&&s| s).count() as f32);
        assert!((1.0..=5.0).contains(&r));
    }
    // Relabelling every block gives the achieved goal itself.
    let mut desired = random_semantic_goal(l, &mut rng);
    for b in 0..5 {
        copy_block_entries(GoalKind::Semantic, l, b, &achieved, &mut desired);
    }
    assert_eq!(desired, achieved);
    assert!(success(GoalKind::Semantic, l, &achieved, &desired));
}

#[test]
fn continuous_reward_is_strict_at_five_centimetres() {
    let l = five();
    let targets: Vec<f32> = (0..5).flat_map(|i| [i as f32, 0.0, 0.5]).collect();
    assert_eq!(continuous_reward(l, &targets, &targets), 5.0);
    assert!(success(GoalKind::Continuous, l, &targets, &targets));
    let mut a = targets.clone();
    a[0] += 0.0499; // block 0 still placed
    a[4] += 0.05; // block 1 exactly 0.05 in y away: not placed
    a[8] -= 0.06; // block 2 too far in z
    assert_eq!(continuous_reward(l, &a, &targets), 3.0);
    assert_eq!(reward(GoalKind::Continuous, l, &a, &targets), 3.0);
    assert!(!success(GoalKind::Continuous, l, &a, &targets));
    assert_eq!(
        blocks_satisfied(GoalKind::Continuous, l, &a, &targets),
        vec![true, false, false, true, true]
    );
    let mut relabelled = targets.clone();
    copy_block_entries(GoalKind::Continuous, l, 1, &a, &mut relabelled);
    assert_eq!(continuous_reward(l, &a, &relabelled), 4.0);
}

#[test]
fn validation_reports_the_failing_values() {
    let l = five();
    assert_eq!(
        validate_goal(GoalKind::Semantic, l, &[1.0; 29]),
        Err(GoalError::GoalLength {
            kind: GoalKind::Semantic,
            expected: 30,
            found: 29
        })
    );
    let mut g = vec![-1.0; 30];
    g[7] = 0.5;
    assert_eq!(
        validate_goal(GoalKind::Semantic, l, &g),
        Err(GoalError::EntryValue {
            index: 7,
            value: 0.5
        })
    );
    let mut c = vec![0.4; 15];
    assert!(validate_goal(GoalKind::Continuous, l, &c).is_ok());
    c[3] = f32::NAN;
    assert!(matches!(
        validate_goal(GoalKind::Continuous, l, &c),
        Err(GoalError::NonFinite { index: 3, .. })
    ));
    assert_eq!(
        validate_positions(l, &[[0.0; 3]; 4]),
        Err(GoalError::PositionCount {
            expected: 5,
            found: 4
        })
    );
    assert!(validate_positions(l, &spread_positions()).is_ok());
}

#[test]
fn goal_kind_names_round_trip() {
    for k in GoalKind::ALL {
        assert_eq!(k.name().parse::<GoalKind>().unwrap(), k);
        assert_eq!(k.to_string(), k.name());
        let json = serde_json::to_string(&k).unwrap();
        assert_eq!(json, format!("\"{}\"", k.name()));
        assert_eq!(serde_json::from_str::<GoalKind>(&json).unwrap(), k);
    }
    assert_eq!(
        "flat".parse::<GoalKind>(),
        Err(GoalError::UnknownKind {
            name: "flat".into()
        })
    );
}

// ---------------------------------------------------------------- classes

#[test]
fn class_names_and_order() {
    let names: Vec<&str> = SemanticClass::ALL.iter().map(|c| c.name()).collect();
    assert_eq!(
        names,
        ["C1", "C2", "C3", "S2", "S3", "S2&S2", "S2&S3", "P3", "P3&S2", "S4", "S5"]
    );
    for (i, c) in SemanticClass::ALL.into_iter().enumerate() {
        assert_eq!(c.index(), i);
        assert_eq!(SemanticClass::from_name(c.name()), Some(c));
        assert_eq!(c.name().parse::<SemanticClass>().unwrap(), c);
        let json = serde_json::to_string(&c).unwrap();
        assert_eq!(json, format!("\"{}\"", c.name()));
        assert_eq!(serde_json::from_str::<SemanticClass>(&json).unwrap(), c);
    }
    assert_eq!(SemanticClass::from_name("S6"), None);
    assert!(SemanticClass::ALL.windows(2).all(|w| w[0] < w[1]));
    let needed: Vec<usize> = SemanticClass::ALL
        .iter()
        .map(|c| c.blocks_needed())
        .collect();
    assert_eq!(needed, [2, 3, 3, 2, 3, 4, 5, 3, 5, 4, 5]);
}

#[test]
fn classes_for_each_block_count() {
    use SemanticClass::*;
    assert_eq!(classes_for(2), vec![C1, S2]);
    assert_eq!(classes_for(3), vec![C1, C2, C3, S2, S3, P3]);
    assert_eq!(classes_for(4), vec![C1, C2, C3, S2, S3, S2S2, P3, S4]);
    assert_eq!(classes_for(5), SemanticClass::ALL.to_vec());
    assert_eq!(classes_for(6), SemanticClass::ALL.to_vec());
}

#[test]
fn class_sizes_for_five_blocks() {
    let l = five();
    let sizes: Vec<usize> = SemanticClass::ALL
        .iter()
        .map(|&c| enumerate_class(l, c).len())
        .collect();
    assert_eq!(sizes, [10, 45, 120, 20, 60, 60, 120, 30, 60, 120, 120]);
}

#[test]
fn class_sizes_for_other_block_counts() {
    let expected: [(usize, &[usize]); 4] = [
        (2, &[1, 0, 0, 2, 0, 0, 0, 0, 0, 0, 0]),
        (3, &[3, 3, 1, 6, 6, 0, 0, 3, 0, 0, 0]),
        (4, &[6, 15, 20, 12, 24, 12, 0, 12, 0, 24, 0]),
        (6, &[15, 105, 455, 30, 120, 180, 720, 60, 360, 360, 720]),
    ];
    for (n, sizes) in expected {
        let l = layout(n);
        let got: Vec<usize> = SemanticClass::ALL
            .iter()
            .map(|&c| enumerate_class(l, c).len())
            .collect();
        assert_eq!(got, sizes, "n = {n}");
        for c in classes_for(n) {
            assert!(!enumerate_class(l, c).is_empty(), "{c} with {n} blocks");
        }
    }
}

#[test]
fn enumerations_are_sorted_distinct_disjoint_and_classify_back() {
    for n in 2..=6 {
        let l = layout(n);
        let mut all = BTreeSet::new();
        for c in SemanticClass::ALL {
            let goals = enumerate_class(l, c);
            for g in &goals {
                assert_eq!(g.len(), l.semantic_len());
                assert!(validate_goal(GoalKind::Semantic, l, g).is_ok());
                assert_eq!(classify_semantic(l, g), Some(c), "n = {n}");
                assert!(all.insert(key(g)), "a goal in two classes or twice");
            }
            // Lexicographic with +1 before -1.
            let keys: Vec<Vec<i8>> = goals.iter().map(|g| key(g)).collect();
            assert!(keys.windows(2).all(|w| w[0] > w[1]), "sorted, {c}, n = {n}");
        }
    }
    let c1 = enumerate_class(five(), SemanticClass::C1);
    assert_eq!(c1[0], goal_with(five(), &[(0, 1)], &[]));
    assert_eq!(c1[9], goal_with(five(), &[(3, 4)], &[]));
}

#[test]
fn class_goals_have_the_described_entries() {
    let l = five();
    let count_true =
        |g: &[f32], range: std::ops::Range<usize>| g[range].iter().filter(|&&v| v > 0.0).count();
    let expect = [
        (SemanticClass::C1, 1, 0),
        (SemanticClass::C2, 2, 0),
        (SemanticClass::C3, 3, 0),
        (SemanticClass::S2, 1, 1),
        (SemanticClass::S3, 2, 2),
        (SemanticClass::S2S2, 2, 2),
        (SemanticClass::S2S3, 3, 3),
        (SemanticClass::P3, 3, 2),
        (SemanticClass::P3S2, 4, 3),
        (SemanticClass::S4, 3, 3),
        (SemanticClass::S5, 4, 4),
    ];
    for (c, n_close, n_above) in expect {
        for g in enumerate_class(l, c) {
            assert_eq!(count_true(&g, 0..10), n_close, "{c}");
            assert_eq!(count_true(&g, 10..30), n_above, "{c}");
        }
    }
    // Specific members, stacks listed top first.
    let s3 = goal_with(l, &[(4, 2), (2, 0)], &[(4, 2), (2, 0)]);
    assert!(enumerate_class(l, SemanticClass::S3).contains(&s3));
    let p3 = goal_with(l, &[(0, 1), (0, 3), (1, 3)], &[(3, 0), (3, 1)]);
    assert!(enumerate_class(l, SemanticClass::P3).contains(&p3));
    let p3s2 = goal_with(
        l,
        &[(0, 1), (0, 3), (1, 3), (2, 4)],
        &[(3, 0), (3, 1), (4, 2)],
    );
    assert_eq!(classify_semantic(l, &p3s2), Some(SemanticClass::P3S2));
}

#[test]
fn classification_rejects_near_misses() {
    let l = five();
    // S2 with an extra close pair to a third block.
    let g = goal_with(l, &[(0, 1), (1, 2)], &[(0, 1)]);
    assert_eq!(classify_semantic(l, &g), None);
    // S3 with the close entry of the ends also true.
    let g = goal_with(l, &[(0, 1), (1, 2), (0, 2)], &[(0, 1), (1, 2)]);
    assert_eq!(classify_semantic(l, &g), None);
    // Above without close.
    let g = goal_with(l, &[], &[(0, 1)]);
    assert_eq!(classify_semantic(l, &g), None);
    // Two blocks on one base (inverted pyramid) is not a class.
    let g = goal_with(l, &[(0, 2), (1, 2), (0, 1)], &[(0, 2), (1, 2)]);
    assert_eq!(classify_semantic(l, &g), None);
    // Four close pairs, no above.
    let g = goal_with(l, &[(0, 1), (0, 2), (0, 3), (0, 4)], &[]);
    assert_eq!(classify_semantic(l, &g), None);
    // A cycle of above entries.
    let g = goal_with(l, &[(0, 1)], &[(0, 1), (1, 0)]);
    assert_eq!(classify_semantic(l, &g), None);
    // Wrong length.
    assert_eq!(classify_semantic(l, &[1.0; 29]), None);
    // Three stacks of 2 need 6 blocks and are not a class.
    let l6 = layout(6);
    let g = goal_with(l6, &[(0, 1), (2, 3), (4, 5)], &[(0, 1), (2, 3), (4, 5)]);
    assert_eq!(classify_semantic(l6, &g), None);
}

/// With 3 and 4 blocks every possible vector is checked: a vector classifies as a class
/// exactly when the class's enumeration contains it.
#[test]
fn classification_matches_enumeration_exhaustively() {
    for n in [3usize, 4] {
        let l = layout(n);
        let mut members = std::collections::BTreeMap::new();
        for c in SemanticClass::ALL {
            for g in enumerate_class(l, c) {
                members.insert(key(&g), c);
            }
        }
        let len = l.semantic_len();
        let mut found = 0;
        for mask in 0u64..(1u64 << len) {
            let g: Vec<f32> = (0..len)
                .map(|e| {
                    if mask >> e & 1 == 1 {
                        ENTRY_TRUE
                    } else {
                        ENTRY_FALSE
                    }
                })
                .collect();
            let class = classify_semantic(l, &g);
            assert_eq!(
                class,
                members.get(&key(&g)).copied(),
                "n = {n}, mask {mask:#x}"
            );
            found += usize::from(class.is_some());
        }
        assert_eq!(found, members.len());
    }
}

#[test]
fn sampling_without_replacement_when_the_class_is_big_enough() {
    let l = five();
    let mut rng = Rng::new(5);
    let goals = sample_class(l, SemanticClass::C3, &mut rng, 24);
    assert_eq!(goals.len(), 24);
    let distinct: BTreeSet<Vec<i8>> = goals.iter().map(|g| key(g)).collect();
    assert_eq!(distinct.len(), 24);
    assert!(goals
        .iter()
        .all(|g| classify_semantic(l, g) == Some(SemanticClass::C3)));
    // Deterministic for a seed, different for another.
    assert_eq!(
        sample_class(l, SemanticClass::C3, &mut Rng::new(5), 24),
        goals
    );
    assert_ne!(
        sample_class(l, SemanticClass::C3, &mut Rng::new(6), 24),
        goals
    );
    // Exactly the class size: a permutation of the class.
    let all = sample_class(l, SemanticClass::S2, &mut rng, 20);
    let set: BTreeSet<Vec<i8>> = all.iter().map(|g| key(g)).collect();
    assert_eq!(set.len(), 20);
}

#[test]
fn sampling_cycles_when_the_class_is_small() {
    let l = five();
    let mut rng = Rng::new(9);
    let goals = sample_class(l, SemanticClass::C1, &mut rng, 24);
    assert_eq!(goals.len(), 24);
    assert_eq!(&goals[0..10], &goals[10..20], "same shuffled order again");
    assert_eq!(&goals[0..4], &goals[20..24]);
    let first: BTreeSet<Vec<i8>> = goals[..10].iter().map(|g| key(g)).collect();
    assert_eq!(first.len(), 10, "every goal once per cycle");
    assert_ne!(
        goals[..10].to_vec(),
        enumerate_class(l, SemanticClass::C1),
        "shuffled"
    );
    // Draws depend only on the class size.
    let (mut a, mut b) = (Rng::new(3), Rng::new(3));
    sample_class(l, SemanticClass::C1, &mut a, 2);
    sample_class(l, SemanticClass::C1, &mut b, 50);
    assert_eq!(a, b);
    // An empty class draws nothing.
    let mut c = Rng::new(3);
    assert!(sample_class(layout(3), SemanticClass::S5, &mut c, 24).is_empty());
    assert_eq!(c, Rng::new(3));
}

// ---------------------------------------------------------------- transfer

fn held_out_count(s: TransferScenario, c: SemanticClass) -> (usize, usize) {
    let l = five();
    let goals = enumerate_class(l, c);
    (
        goals.iter().filter(|g| is_held_out(s, l, g)).count(),
        goals.len(),
    )
}

#[test]
fn combinations_hold_out_exactly_the_three_combination_classes() {
    use SemanticClass::*;
    for c in SemanticClass::ALL {
        let (held, size) = held_out_count(TransferScenario::Combinations, c);
        if matches!(c, S2S2 | S2S3 | P3S2) {
            assert_eq!(held, size, "{c}");
        } else {
            assert_eq!(held, 0, "{c}");
        }
    }
    assert_eq!(
        held_out_count(TransferScenario::Combinations, S2S2),
        (60, 60)
    );
    assert_eq!(
        held_out_count(TransferScenario::Combinations, S2S3),
        (120, 120)
    );
    assert_eq!(
        held_out_count(TransferScenario::Combinations, P3S2),
        (60, 60)
    );
    // Only full goals: a partial combination is not held out.
    let l = five();
    let partial = goal_with(l, &[(0, 1), (2, 3), (1, 2)], &[(0, 1), (2, 3)]);
    assert!(!is_held_out(TransferScenario::Combinations, l, &partial));
}

#[test]
fn pyramids_and_stacks_hold_out_the_patterns() {
    use SemanticClass::*;
    let s = TransferScenario::PyramidsAndStacks;
    assert_eq!(held_out_count(s, P3), (30, 30));
    assert_eq!(held_out_count(s, S3), (60, 60));
    for c in [P3S2, S2S3, S4, S5] {
        let (held, size) = held_out_count(s, c);
        assert_eq!(held, size, "{c}");
    }
    for c in [C1, C2, C3, S2, S2S2] {
        assert_eq!(held_out_count(s, c).0, 0, "{c}");
    }
    // Whatever the close entries say.
    let l = five();
    let chain_no_close = goal_with(l, &[], &[(0, 1), (1, 2)]);
    assert!(is_held_out(s, l, &chain_no_close));
    assert!(has_stack3_pattern(l, &chain_no_close));
    assert!(!has_pyramid_pattern(l, &chain_no_close));
    let pyramid_all_close = goal_with(
        l,
        &[(0, 1), (0, 2), (0, 3), (0, 4), (3, 4)],
        &[(2, 0), (2, 4)],
    );
    assert!(is_held_out(s, l, &pyramid_all_close));
    assert!(has_pyramid_pattern(l, &pyramid_all_close));
    // Two blocks on one base and a 2-cycle are neither pattern.
    let inverted = goal_with(l, &[], &[(0, 2), (1, 2)]);
    assert!(!is_held_out(s, l, &inverted));
    let cycle = goal_with(l, &[], &[(0, 1), (1, 0)]);
    assert!(!is_held_out(s, l, &cycle));
    // A physically built tower of 3 is held out.
    let mut p = spread_positions();
    p[3] = [1.3, 0.75, 0.425];
    p[0] = [1.3, 0.75, 0.475];
    p[4] = [1.3, 0.75, 0.525];
    assert!(is_held_out(s, l, &semantic_achieved(l, &p)));
}

#[test]
fn no_scenario_holds_nothing_out() {
    let l = five();
    for c in SemanticClass::ALL {
        assert_eq!(held_out_count(TransferScenario::None, c).0, 0);
    }
    // Any vector, even a continuous one.
    assert!(!is_held_out(TransferScenario::None, l, &[0.4; 15]));
}

#[test]
fn scenario_test_classes_and_names() {
    use SemanticClass::*;
    let l = five();
    assert_eq!(scenario_test_classes(TransferScenario::None, l), vec![]);
    assert_eq!(
        scenario_test_classes(TransferScenario::Combinations, l),
        vec![S2S2, S2S3, P3S2]
    );
    assert_eq!(
        scenario_test_classes(TransferScenario::PyramidsAndStacks, l),
        vec![S3, P3, P3S2]
    );
    assert_eq!(
        scenario_test_classes(TransferScenario::PyramidsAndStacks, layout(3)),
        vec![S3, P3]
    );
    assert_eq!(paper_test_classes(2), &[P3, P3S2]);
    assert_eq!(paper_test_classes(3), &[S3]);
    for s in TransferScenario::ALL {
        assert_eq!(s.as_str().parse::<TransferScenario>().unwrap(), s);
        let json = serde_json::to_string(&s).unwrap();
        assert_eq!(json, format!("\"{}\"", s.as_str()));
        for &k in s.paper_scenarios() {
            assert_eq!(TransferScenario::from_paper_scenario(k), Some(s));
        }
    }
    assert_eq!(
        "3".parse::<TransferScenario>().unwrap(),
        TransferScenario::PyramidsAndStacks
    );
    assert_eq!(
        "1".parse::<TransferScenario>().unwrap(),
        TransferScenario::Combinations
    );
    assert!("4".parse::<TransferScenario>().is_err());
    // Every test class is held out in its own run.
    for s in TransferScenario::ALL {
        for c in scenario_test_classes(s, l) {
            let (held, size) = held_out_count(s, c);
            assert_eq!(held, size, "{s} {c}");
        }
    }
}

// ---------------------------------------------------------------- continuous goals

#[test]
fn continuous_goals_follow_the_stack_recipe() {
    let l = five();
    let start = [1.34, 0.75];
    let mut rng = Rng::new(21);
    for trial in 0..400 {
        let k = trial % 5;
        let g = sample_continuous_goal(l, k, start, &mut rng);
        assert_eq!(g.len(), 15);
        let t: Vec<[f32; 3]> = g.chunks(3).map(|c| [c[0], c[1], c[2]]).collect();
        let base = t[0];
        assert!((base[0] - start[0]).abs() <= R && (base[1] - start[1]).abs() <= R);
        assert_eq!(base[2], TABLE_BLOCK_Z_M);
        for i in 1..=k {
            assert_eq!([t[i][0], t[i][1]], [base[0], base[1]]);
            assert!((t[i][2] - (0.425 + 0.05 * i as f32)).abs() < 1e-6);
            assert!(above(t[i], t[i - 1]));
        }
        for i in k + 1..5 {
            assert_eq!(t[i][2], TABLE_BLOCK_Z_M);
            assert!((t[i][0] - start[0]).abs() <= R && (t[i][1] - start[1]).abs() <= R);
            for j in 0..i {
                let d = ((t[i][0] - t[j][0]).powi(2) + (t[i][1] - t[j][1]).powi(2)).sqrt();
                assert!(d >= TARGET_MIN_XY_M, "table target {i} too near target {j}");
            }
        }
        // The targets themselves achieve the goal.
        assert!(success(GoalKind::Continuous, l, &g, &g));
        // The stacked part of the semantic configuration is a chain of k + 1.
        let sem = semantic_achieved(l, &t);
        assert_eq!(has_stack3_pattern(l, &sem), k >= 2);
    }
    // Determinism.
    let a = sample_continuous_goal(l, 3, start, &mut Rng::new(1));
    let b = sample_continuous_goal(l, 3, start, &mut Rng::new(1));
    assert_eq!(a, b);
}

#[test]
fn with_more_than_four_blocks_the_base_is_drawn_clear_of_the_gripper_start() {
    let start = [1.34, 0.75];
    let from_start = |g: &[f32]| ((g[0] - start[0]).powi(2) + (g[1] - start[1]).powi(2)).sqrt();
    let draw = |l, base_draw, seed| {
        let mut rng = Rng::new(seed);
        (0..500)
            .map(|i| sample_continuous_goal_with(l, i % 5, start, base_draw, &mut rng))
            .collect::<Vec<_>>()
    };
    let clear = draw(five(), BaseDraw::ClearOfStart, 3);
    assert!(clear
        .iter()
        .all(|g| from_start(g) >= BASE_CLEAR_OF_START_XY_M));
    // The rest of the recipe holds: the base stays in the square.
    assert!(clear
        .iter()
        .all(|g| (g[0] - start[0]).abs() <= R && (g[1] - start[1]).abs() <= R));
    // Drawn anywhere, about 28% of bases (pi 0.09^2 / 0.3^2) fall within 0.09 m.
    let anywhere = draw(five(), BaseDraw::Anywhere, 3);
    let near = anywhere
        .iter()
        .filter(|g| from_start(g) < BASE_CLEAR_OF_START_XY_M)
        .count();
    assert!((90..200).contains(&near), "{near} of 500 near the start");
    // The single draw is the draw of the plain sampler, byte for byte.
    let mut rng = Rng::new(3);
    let plain: Vec<Vec<f32>> = (0..500)
        .map(|i| sample_continuous_goal(five(), i % 5, start, &mut rng))
        .collect();
    assert_eq!(plain, anywhere);
    // With 4 blocks or fewer the rule does not apply: the same draws.
    for n in [2, 3, 4] {
        let l = layout(n);
        let k = |i: usize| i % n;
        let mut a = Rng::new(9);
        let mut b = Rng::new(9);
        for i in 0..100 {
            assert_eq!(
                sample_continuous_goal_with(l, k(i), start, BaseDraw::ClearOfStart, &mut a),
                sample_continuous_goal_with(l, k(i), start, BaseDraw::Anywhere, &mut b)
            );
        }
    }
    assert!(BaseDraw::ClearOfStart.redraws(5) && !BaseDraw::ClearOfStart.redraws(4));
    assert!(!BaseDraw::Anywhere.redraws(6));
}

#[test]
fn continuous_class_ranges() {
    assert_eq!(continuous_classes_for(5), vec![0, 1, 2, 3, 4]);
    assert_eq!(continuous_classes_for(6), vec![0, 1, 2, 3, 4]);
    assert_eq!(continuous_classes_for(3), vec![0, 1, 2]);
    assert_eq!(continuous_class_count(layout(2)), 2);
    assert_eq!(continuous_class_name(0), Some("no stack"));
    assert_eq!(continuous_class_name(4), Some("S~5"));
    assert_eq!(continuous_class_name(5), None);
    let mut rng = Rng::new(0);
    assert_eq!(
        try_sample_continuous_goal(layout(3), 3, [1.34, 0.75], &mut rng),
        Err(GoalError::ContinuousClass {
            class_k: 3,
            max: 2,
            n_blocks: 3
        })
    );
    assert_eq!(
        try_sample_continuous_goal(layout(6), 5, [1.34, 0.75], &mut rng),
        Err(GoalError::ContinuousClass {
            class_k: 5,
            max: 4,
            n_blocks: 6
        })
    );
    let g6 = sample_continuous_goal(layout(6), 4, [1.34, 0.75], &mut rng);
    assert_eq!(g6.len(), 18);
}

#[test]
#[should_panic]
fn continuous_goal_panics_on_a_too_high_class() {
    sample_continuous_goal(five(), 5, [1.34, 0.75], &mut Rng::new(0));
}

#[test]
fn stack_positions_respect_the_slot_assignment() {
    let l = five();
    let mut rng = Rng::new(4);
    for height in 1..=5 {
        let slots = random_slots(l, &mut rng);
        let p = stack_positions(l, height, &slots, [1.34, 0.75], RESET_MIN_XY_M, &mut rng).unwrap();
        for s in 1..height {
            let (upper, lower) = (p[slots[s]], p[slots[s - 1]]);
            assert!(above(upper, lower));
            assert_eq!(upper[0..2], lower[0..2]);
        }
        for s in height..5 {
            assert_eq!(p[slots[s]][2], TABLE_BLOCK_Z_M);
            for r in 0..s {
                let (a, b) = (p[slots[s]], p[slots[r]]);
                let d = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
                assert!(d >= RESET_MIN_XY_M);
            }
        }
        if height >= 2 {
            let sem = semantic_achieved(l, &p);
            let top_chain: Vec<(usize, usize)> =
                (1..height).map(|s| (slots[s], slots[s - 1])).collect();
            for &(a, b) in &top_chain {
                assert_eq!(sem[l.above_index(a, b)], ENTRY_TRUE);
            }
        }
    }
    let p = table_positions(l, [1.34, 0.75], RESET_MIN_XY_M, &mut rng);
    let sem = semantic_achieved(l, &p);
    assert!(
        sem[10..].iter().all(|&v| v == ENTRY_FALSE),
        "nothing stacked"
    );
    assert_eq!(
        stack_positions(l, 0, &[0, 1, 2, 3, 4], [1.34, 0.75], 0.06, &mut rng),
        Err(GoalError::StackHeight {
            height: 0,
            n_blocks: 5
        })
    );
    assert_eq!(
        stack_positions(l, 2, &[0, 1, 1, 3, 4], [1.34, 0.75], 0.06, &mut rng),
        Err(GoalError::SlotAssignment {
            slots: vec![0, 1, 1, 3, 4],
            n_blocks: 5
        })
    );
    assert!(stack_positions(l, 2, &[0, 1, 2, 3], [1.34, 0.75], 0.06, &mut rng).is_err());
    assert!(stack_positions(l, 2, &[0, 1, 2, 3, 5], [1.34, 0.75], 0.06, &mut rng).is_err());
}

#[test]
fn table_sampling_always_terminates() {
    let mut rng = Rng::new(8);
    let earlier = [[1.34, 0.75]];
    // An impossible distance: the fallback returns the best candidate after bounded tries.
    let xy = sample_table_xy(&mut rng, [1.34, 0.75], &earlier, 10.0);
    assert!((xy[0] - 1.34).abs() <= R && (xy[1] - 0.75).abs() <= R);
    // No earlier points: the first draw is accepted.
    let mut a = Rng::new(8);
    let mut b = Rng::new(8);
    let first = sample_table_xy(&mut a, [0.0, 0.0], &[], 0.06);
    let x = b.range_f32(-0.15, 0.15);
    let y = b.range_f32(-0.15, 0.15);
    assert_eq!(first, [x, y]);
    // Six blocks at the reset spacing fit comfortably.
    let p = table_positions(layout(6), [1.34, 0.75], RESET_MIN_XY_M, &mut rng);
    assert_eq!(p.len(), 6);
}

#[test]
fn random_semantic_goals_are_sign_vectors() {
    let l = five();
    let mut rng = Rng::new(1);
    let g = random_semantic_goal(l, &mut rng);
    assert!(validate_goal(GoalKind::Semantic, l, &g).is_ok());
    assert_eq!(random_semantic_goal(l, &mut Rng::new(1)), g);
}

#[test]
fn lifted_stacked_tells_a_block_in_the_air_from_one_on_another() {
    let rest = BLOCK_REST_Z_M;
    let on_table = [[1.2, 0.7, rest], [1.4, 0.7, rest]];
    assert_eq!(lifted_stacked(&on_table), LiftedStacked::default());
    // Raised by the threshold, nothing under it: lifted (a tipped cube rises about 1 cm).
    let raised = [[1.2, 0.7, rest + LIFTED_ABOVE_REST_M], [1.4, 0.7, rest]];
    let tipped = [[1.2, 0.7, rest + 0.01], [1.4, 0.7, rest]];
    assert_eq!(
        lifted_stacked(&raised),
        LiftedStacked {
            lifted: true,
            stacked: false
        }
    );
    assert_eq!(lifted_stacked(&tipped), LiftedStacked::default());
    // On the other block: stacked, and the block on top is not "lifted".
    let stacked = [[1.2, 0.7, rest + 0.05], [1.2, 0.7, rest]];
    assert_eq!(
        lifted_stacked(&stacked),
        LiftedStacked {
            lifted: false,
            stacked: true
        }
    );
    // A stack and a third block held in the air: both.
    let both = [
        [1.2, 0.7, rest + 0.05],
        [1.2, 0.7, rest],
        [1.4, 0.9, rest + 0.1],
    ];
    assert_eq!(
        lifted_stacked(&both),
        LiftedStacked {
            lifted: true,
            stacked: true
        }
    );
}

#[test]
fn air_targets_rise_by_at_most_their_bound_and_draw_nothing_at_zero() {
    let l = GoalLayout::new(1).unwrap();
    let start = [1.34, 0.75];
    let mut rng = Rng::new(9);
    let table = sample_continuous_goal(l, 0, start, &mut rng);
    // At 0 no draw is made: the stream goes on as without the setting.
    let (mut a, mut b) = (Rng::new(4), Rng::new(4));
    let mut g = table.clone();
    lift_air_target(&mut g, 0.0, &mut a);
    assert_eq!(g, table);
    assert_eq!(a.next_u64(), b.next_u64());
    // At 1 every target rises, xy kept, within the bound.
    let mut raised = 0;
    for _ in 0..200 {
        let mut g = table.clone();
        lift_air_target(&mut g, 1.0, &mut rng);
        assert_eq!(g[..2], table[..2]);
        let lift = g[2] - table[2];
        assert!((0.0..AIR_TARGET_MAX_LIFT_M).contains(&lift), "{lift}");
        raised += usize::from(lift > 0.05);
    }
    // U(0, 0.2): three in four targets more than 5 cm up, out of reach of a pushed block.
    assert!((120..180).contains(&raised), "{raised}");
    let mut half = 0;
    for _ in 0..400 {
        let mut g = table.clone();
        lift_air_target(&mut g, 0.5, &mut rng);
        half += usize::from(g[2] > table[2]);
    }
    assert!((160..240).contains(&half), "{half}");
}
