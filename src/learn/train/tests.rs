use super::buffer::{EpisodeShape, ReplayBuffer, StoredEpisode};
use super::her::{sample_batch, FUTURE_P};
use crate::sim::demo::{plan, Builder, Strategy};
use crate::sim::goals::{self, GoalKind, GoalLayout, SemanticClass};
use crate::sim::rng::Rng;
use crate::sim::world::{ResetKind, World, WorldConfig};

const STEPS: usize = 60;

/// A short scripted episode (so achieved goals change) and the block positions after each step.
fn episode(kind: GoalKind, seed: u64) -> (StoredEpisode, Vec<Vec<[f32; 3]>>) {
    let config = WorldConfig::default();
    let layout = GoalLayout::new(config.n_blocks).unwrap();
    let semantic = goals::sample_class(layout, SemanticClass::S2, &mut Rng::new(seed), 1).remove(0);
    let mut world = World::new(&config, ResetKind::Semantic, seed).unwrap();
    let moves = plan(
        layout,
        &semantic,
        &world.block_positions(),
        Strategy::BottomUp,
        &mut Rng::new(seed),
    )
    .unwrap();
    let mut builder = Builder::new(moves);
    let goal = match kind {
        GoalKind::Semantic => semantic,
        GoalKind::Continuous => {
            goals::sample_continuous_goal(layout, 1, [1.34, 0.75], &mut Rng::new(seed))
        }
    };
    let achieved_of =
        |w: &World| crate::trace::rollout::achieved_goal(kind, layout, &w.block_positions());
    let mut e = StoredEpisode {
        obs: world.observation(),
        achieved: achieved_of(&world),
        actions: Vec::new(),
        goal,
        steps: STEPS,
        class: 0,
    };
    let mut positions = vec![world.block_positions()];
    for _ in 0..STEPS {
        let a = builder.act(&world);
        world.step(a);
        e.actions.extend_from_slice(&a);
        e.obs.extend(world.observation());
        e.achieved.extend(achieved_of(&world));
        positions.push(world.block_positions());
    }
    (e, positions)
}

fn check_relabelling(kind: GoalKind) {
    let layout = GoalLayout::new(5).unwrap();
    let shape = EpisodeShape {
        obs_len: 85,
        goal_len: layout.goal_len(kind),
        action_len: 4,
        steps: STEPS,
    };
    let mut buffer = ReplayBuffer::new(shape, 10);
    let mut positions = Vec::new();
    for seed in 0..3 {
        let (e, p) = episode(kind, seed);
        buffer.store(e, &mut Rng::new(seed)).unwrap();
        positions.push(p);
    }
    let batch = sample_batch(&buffer, kind, layout, 512, FUTURE_P, &mut Rng::new(9));
    let gl = shape.goal_len;
    let mut relabelled_blocks = 0;
    for row in 0..batch.n {
        let (slot, t) = batch.origin[row];
        let ep = buffer.episode(slot);
        let goal = &batch.goal[row * gl..(row + 1) * gl];
        let chosen = &batch.relabel_steps[row];
        // Only the chosen blocks' entries may differ from the episode's goal.
        let mut touchable = vec![false; gl];
        for (block, future) in chosen.iter().enumerate() {
            if let Some(f) = future {
                assert!(
                    (t + 1..=STEPS).contains(f),
                    "t' = {f} outside [t+1, T] for t = {t}"
                );
                relabelled_blocks += 1;
                for e in layout.entries(kind, block) {
                    touchable[e] = true;
                }
            }
        }
        for e in 0..gl {
            if !touchable[e] {
                assert_eq!(
                    goal[e].to_bits(),
                    ep.goal[e].to_bits(),
                    "entry {e} changed without its block being relabelled"
                );
            }
        }
        // The last relabelled block's entries are exactly what was achieved at its t'.
        if let Some((block, Some(f))) = chosen.iter().enumerate().rev().find(|(_, f)| f.is_some()) {
            for e in layout.entries(kind, block) {
                assert_eq!(goal[e], ep.achieved_at(*f, gl)[e]);
            }
        }
        // The reward is the world's reward for the relabelled goal after the step, computed
        // here from the block positions, independently of the stored achieved goals.
        let after = crate::trace::rollout::achieved_goal(kind, layout, &positions[slot][t + 1]);
        assert_eq!(
            batch.rewards[row],
            goals::reward(kind, layout, &after, goal)
        );
    }
    // About 80% of the blocks are relabelled.
    let share = relabelled_blocks as f64 / (batch.n * 5) as f64;
    assert!((0.75..0.85).contains(&share), "relabelled share {share}");
}

#[test]
fn mc_her_relabels_only_the_chosen_blocks_semantic() {
    check_relabelling(GoalKind::Semantic);
}

#[test]
fn mc_her_relabels_only_the_chosen_blocks_continuous() {
    check_relabelling(GoalKind::Continuous);
}

#[test]
fn relabelling_makes_rewarding_transitions_from_failures() {
    // Hindsight goals are goals the episode did reach, block by block: they pay more than the
    // goal it pursued. That is the point of MC-HER.
    let layout = GoalLayout::new(5).unwrap();
    let shape = EpisodeShape {
        obs_len: 85,
        goal_len: 30,
        action_len: 4,
        steps: STEPS,
    };
    let mut buffer = ReplayBuffer::new(shape, 4);
    buffer
        .store(episode(GoalKind::Semantic, 4).0, &mut Rng::new(0))
        .unwrap();
    let with = sample_batch(
        &buffer,
        GoalKind::Semantic,
        layout,
        256,
        FUTURE_P,
        &mut Rng::new(1),
    );
    let without = sample_batch(
        &buffer,
        GoalKind::Semantic,
        layout,
        256,
        0.0,
        &mut Rng::new(1),
    );
    let mean = |b: &super::her::Batch| b.rewards.iter().sum::<f32>() / b.n as f32;
    assert!(
        mean(&with) > mean(&without),
        "{} vs {}",
        mean(&with),
        mean(&without)
    );
}

#[test]
fn relabelled_goals_for_the_normaliser_come_from_the_future_of_each_step() {
    let layout = GoalLayout::new(5).unwrap();
    let kind = GoalKind::Continuous;
    let (e, _) = episode(kind, 3);
    let gl = layout.goal_len(kind);
    let goals = super::her::relabelled_goals(&e, kind, layout, FUTURE_P, &mut Rng::new(9));
    assert_eq!(goals.len(), STEPS * gl);
    let mut relabelled = 0;
    for (t, goal) in goals.chunks_exact(gl).enumerate() {
        for b in 0..5 {
            let entries = &goal[3 * b..3 * b + 3];
            if entries == &e.goal[3 * b..3 * b + 3] {
                continue;
            }
            relabelled += 1;
            // Some t' in [t + 1, T]: the achieved position after step t' - 1.
            assert!(
                (t + 1..=STEPS).any(|f| &e.achieved_at(f, gl)[3 * b..3 * b + 3] == entries),
                "step {t}, block {b}: not a future achieved position"
            );
        }
    }
    assert!(
        relabelled > STEPS * 5 / 2,
        "about 0.8 of the entries: {relabelled}"
    );
}

#[test]
fn a_replay_class_absent_from_the_buffer_gives_way_to_a_uniform_episode() {
    use super::her::{sample_batch_weighted, ReplayClasses};
    let layout = GoalLayout::new(5).unwrap();
    let kind = GoalKind::Semantic;
    let (e, _) = episode(kind, 1);
    let shape = EpisodeShape {
        obs_len: 85,
        goal_len: layout.goal_len(kind),
        action_len: 4,
        steps: STEPS,
    };
    let mut buffer = ReplayBuffer::new(shape, 10);
    let mut rng = Rng::new(0);
    for class in [0, 2] {
        let ep = StoredEpisode { class, ..e.clone() };
        buffer.store(ep, &mut rng).unwrap();
    }
    // Class 1 is absent and most likely; class 2 is held but has probability 0.
    let p = [0.1, 0.9, 0.0];
    let share_of_class_2 = |absent_uniform: bool| {
        let classes = ReplayClasses {
            p: &p,
            absent_uniform,
        };
        let b = sample_batch_weighted(
            &buffer,
            kind,
            layout,
            2000,
            0.8,
            Some(classes),
            &mut Rng::new(5),
        );
        let n = b
            .origin
            .iter()
            .filter(|(slot, _)| buffer.episode(*slot).class == 2)
            .count();
        n as f64 / 2000.0
    };
    // The original: 0.9 of the draws fall back to the whole buffer, half of it class 2.
    assert!((share_of_class_2(true) - 0.45).abs() < 0.05);
    // Renormalised over the held classes with weight: class 0 only.
    assert_eq!(share_of_class_2(false), 0.0);
}
