//! The replay's guarantee, tested by tampering: one bit of one field of the world's evolving
//! state changed right after a step's physics (a block's velocity, a contact's cached impulse,
//! a finger motor's target) makes the recorded state of that step differ from the replayed
//! one, and the replay names exactly that step. Both world hashes a trace may carry are
//! tested: XXH3 (`world_xxh3`, what traces carry now) and blake3 (`world_hash`, older traces).

use rapier3d::prelude::JointAxis;

use crate::analysis::replay::replay_episode;
use crate::sim::demo::{plan, Builder, Strategy};
use crate::sim::goals::{sample_class, GoalKind, GoalLayout, SemanticClass};
use crate::sim::rng::Rng;
use crate::sim::world::{ResetKind, World, WorldConfig};
use crate::trace::pb;
use crate::trace::rollout::{run_episode, EpisodeSpec, Recorded, EPISODE_STEPS};
use crate::trace::Episode;

/// The step whose state is tampered with: the scripted hand is carrying or placing a block,
/// with blocks resting on the table and on each other.
const TAMPERED_STEP: usize = 60;

/// The step field that carries the world hash.
#[derive(Clone, Copy, Debug)]
enum HashField {
    Xxh3,
    Blake3,
}

const HASH_FIELDS: [HashField; 2] = [HashField::Xxh3, HashField::Blake3];

/// Records `world`'s hash in `step`'s `field`, the other field empty.
fn set_hash(step: &mut pb::Step, world: &World, field: HashField) {
    step.world_hash.clear();
    step.world_xxh3.clear();
    match field {
        HashField::Xxh3 => step.world_xxh3 = world.state_xxh3().to_vec(),
        HashField::Blake3 => step.world_hash = world.state_hash().to_vec(),
    }
}

/// `x` with its lowest mantissa bit flipped.
fn flip(x: f32) -> f32 {
    f32::from_bits(x.to_bits() ^ 1)
}

/// A scripted 2-stack episode recorded as training records it, with its actions.
fn recorded_by_rollout() -> (WorldConfig, EpisodeSpec, Vec<[f32; 4]>, Recorded) {
    let config = WorldConfig::default();
    let layout = GoalLayout::new(config.n_blocks).unwrap();
    let goal = sample_class(layout, SemanticClass::S2, &mut Rng::new(11), 1).remove(0);
    let spec = EpisodeSpec {
        episode_id: 0,
        phase: pb::Phase::Demo,
        goal_kind: GoalKind::Semantic,
        goal_class: "S2".into(),
        desired_goal: goal.clone(),
        reset_kind: ResetKind::Semantic,
        reset_seed: 11,
        continues: None,
        policy: "scripted:bottom-up".into(),
        epoch: 0,
        steps: EPISODE_STEPS,
    };
    let start = World::new(&config, spec.reset_kind, spec.reset_seed).unwrap();
    let moves = plan(
        layout,
        &goal,
        &start.block_positions(),
        Strategy::BottomUp,
        &mut Rng::new(11),
    )
    .unwrap();
    let mut builder = Builder::new(moves);
    let mut actions = Vec::new();
    let mut policy = |w: &World| {
        let a = builder.act(w);
        actions.push(a);
        a
    };
    let mut records = Recorded::default();
    run_episode(&config, &spec, &mut policy, &mut records).unwrap();
    (config, spec, actions, records)
}

/// [`recorded_by_rollout`]'s episode with its world hashes in `field`.
fn recorded(field: HashField) -> (WorldConfig, EpisodeSpec, Vec<[f32; 4]>, Recorded) {
    let (config, spec, actions, mut records) = recorded_by_rollout();
    let mut world = World::new(&config, spec.reset_kind, spec.reset_seed).unwrap();
    for (a, step) in actions.iter().zip(&mut records.steps) {
        world.step(*a);
        set_hash(step, &world, field);
    }
    (config, spec, actions, records)
}

/// The recorded episode, but with [`TAMPERED_STEP`]'s recorded state taken from a world that
/// `tamper` changed right after that step's physics. Also whether the tampering changed the
/// state's bytes at all.
fn tampered(field: HashField, tamper: impl Fn(&mut World)) -> (WorldConfig, Episode, bool) {
    let (config, spec, actions, mut records) = recorded(field);
    let mut world = World::new(&config, spec.reset_kind, spec.reset_seed).unwrap();
    for a in &actions[..=TAMPERED_STEP] {
        world.step(*a);
    }
    let before = world.snapshot();
    tamper(&mut world);
    let changed = world.snapshot() != before;
    set_hash(&mut records.steps[TAMPERED_STEP], &world, field);
    let episode = Episode {
        start: records.start.unwrap(),
        steps: records.steps,
        end: records.end,
    };
    (config, episode, changed)
}

/// Replays `episode` and checks that it stops at [`TAMPERED_STEP`] on the world state.
fn assert_caught_at_the_tampered_step(what: &str, config: &WorldConfig, episode: &Episode) {
    let verdict = replay_episode(config, episode);
    let d = verdict
        .divergence
        .unwrap_or_else(|| panic!("{what}: the tampered episode verified"));
    assert_eq!(d.step, Some(TAMPERED_STEP as u32), "{what}: caught at {d}");
    assert_eq!(d.quantity, "world hash", "{what}: caught at {d}");
    assert_eq!(verdict.steps_verified, TAMPERED_STEP as u32, "{what}");
}

#[test]
fn untampered_scripted_episode_verifies_every_step() {
    for field in HASH_FIELDS {
        let (config, _, _, records) = recorded(field);
        assert!(records.steps.iter().all(|s| match field {
            HashField::Xxh3 => s.world_xxh3.len() == 16 && s.world_hash.is_empty(),
            HashField::Blake3 => s.world_hash.len() == 32 && s.world_xxh3.is_empty(),
        }));
        let episode = Episode {
            start: records.start.unwrap(),
            steps: records.steps,
            end: records.end,
        };
        let verdict = replay_episode(&config, &episode);
        assert_eq!(verdict.divergence, None, "{field:?}");
        assert_eq!(verdict.steps_verified, EPISODE_STEPS, "{field:?}");
    }
}

#[test]
fn a_rollout_records_the_xxh3_world_hash_alone() {
    let (_, _, _, by_rollout) = recorded_by_rollout();
    let (_, _, _, rehashed) = recorded(HashField::Xxh3);
    assert_eq!(by_rollout.steps, rehashed.steps);
}

#[test]
fn one_bit_of_a_block_velocity_is_caught_at_its_step() {
    for field in HASH_FIELDS {
        let (config, episode, changed) = tampered(field, |w| {
            let h = w.block_body(0);
            let body = &mut w.physics_mut().bodies[h];
            let mut v = body.linvel();
            v.x = flip(v.x);
            body.set_linvel(v, false);
        });
        assert!(changed, "the velocity's bit is part of the state");
        assert_caught_at_the_tampered_step(
            &format!("block velocity, {field:?}"),
            &config,
            &episode,
        );
    }
}

#[test]
fn one_bit_of_a_contact_cache_entry_is_caught_at_its_step() {
    for field in HASH_FIELDS {
        let (config, episode, changed) = tampered(field, |w| {
            // The narrow phase offers no mutable access to its contacts: read a cached impulse,
            // then flip that value's bit in the narrow phase's bytes, where its four bytes must
            // occur once.
            let narrow_phase = &mut w.physics_mut().narrow_phase;
            let impulse = narrow_phase
                .contact_pairs()
                .flat_map(|pair| pair.manifolds())
                .flat_map(|manifold| &manifold.points)
                .map(|point| point.data.warmstart_impulse)
                .find(|&x| x != 0.0)
                .expect("a contact with a cached impulse at the tampered step");
            let mut bytes = bincode::serialize(&*narrow_phase).unwrap();
            let pattern = impulse.to_le_bytes();
            let at: Vec<usize> = (0..bytes.len() - 3)
                .filter(|&i| bytes[i..i + 4] == pattern)
                .collect();
            assert_eq!(
                at.len(),
                1,
                "the impulse {impulse} occurs once in the bytes"
            );
            // The round trip alone changes nothing: what changes is the one bit.
            let untouched: rapier3d::prelude::NarrowPhase = bincode::deserialize(&bytes).unwrap();
            assert_eq!(bincode::serialize(&untouched).unwrap(), bytes);
            bytes[at[0]] ^= 1;
            *narrow_phase = bincode::deserialize(&bytes).unwrap();
        });
        assert!(changed, "the contact's cached impulse is part of the state");
        assert_caught_at_the_tampered_step(&format!("contact cache, {field:?}"), &config, &episode);
    }
}

#[test]
fn one_bit_of_a_finger_motor_is_caught_at_its_step() {
    for field in HASH_FIELDS {
        let (config, episode, changed) = tampered(field, |w| {
            let j = w.finger_joint(0);
            let joint = w.physics_mut().impulse_joints.get_mut(j, false).unwrap();
            let motor = &mut joint.data.motors[JointAxis::LinX as usize];
            motor.target_pos = flip(motor.target_pos);
        });
        assert!(changed, "the motor's target is part of the state");
        assert_caught_at_the_tampered_step(&format!("finger motor, {field:?}"), &config, &episode);
    }
}
