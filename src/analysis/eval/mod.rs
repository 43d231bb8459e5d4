//! Analysis of replayed episodes: what the re-simulated states say beyond the verdict.
//!
//! [`evaluate_episode`] replays an episode keeping its trajectory and, for a verified failure,
//! names its kind ([`failure::classify`]) and counts what it did with the blocks
//! ([`BlockHandling`]). Only verified episodes are classified and counted: after a divergence
//! the replayed states are no longer the recorded episode's.

pub mod cases;
pub mod failure;

pub use failure::{classify, FailureKind, UnmetEntries};

use crate::analysis::replay::{replay_episode_with, EpisodeVerdict, Trajectory, VerifiedEnd};
use crate::sim::goals::{lifted_stacked, GoalLayout};
use crate::sim::world::WorldConfig;
use crate::trace::Episode;

pub use crate::sim::goals::LIFTED_ABOVE_REST_M;

/// What an episode did with the blocks, from its re-simulated states: the experience that
/// hindsight relabelling can turn into goals. A stack goal can only be relabelled from an
/// episode in which a block was, at some step, directly on another.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BlockHandling {
    /// Steps after which some block was lifted: its centre [`LIFTED_ABOVE_REST_M`] or more
    /// above its resting height, with no block under it.
    pub lifted_steps: u32,
    /// Steps after which some block was directly on another (the *above* predicate).
    pub stacked_steps: u32,
    /// A block was on another after the last step (the configuration goal discovery keeps).
    pub stacked_at_end: bool,
}

impl BlockHandling {
    /// Counted over every step of `trajectory` (not its start state).
    pub fn of(trajectory: &Trajectory) -> BlockHandling {
        let mut h = BlockHandling::default();
        let mut last_stacked = false;
        for step in &trajectory.steps {
            let state = lifted_stacked(&step.blocks);
            h.stacked_steps += u32::from(state.stacked);
            h.lifted_steps += u32::from(state.lifted);
            last_stacked = state.stacked;
        }
        h.stacked_at_end = last_stacked;
        h
    }
}

/// One episode's replay verdict and, for a verified failure, its kind.
#[derive(Clone, Debug, PartialEq)]
pub struct EpisodeOutcome {
    pub verdict: EpisodeVerdict,
    /// `None` for a success, and for an episode that did not verify.
    pub failure: Option<FailureKind>,
    /// A verified failure's goal entries unmet at its last step, by kind.
    pub unmet: Option<UnmetEntries>,
    /// What a verified episode did with the blocks (`None` for one that did not verify).
    pub handling: Option<BlockHandling>,
}

/// Replays `episode` (after the episode it continues, whose verified end is `continued`, if it
/// continues one) keeping its trajectory, classifies it if it verified and failed, and drops
/// the trajectory. Keeping it costs a small fraction of the replay (the states are copied out
/// of a world that is stepped anyway), so every episode is replayed once.
pub fn evaluate_episode(
    config: &WorldConfig,
    episode: &Episode,
    continued: Option<VerifiedEnd>,
) -> EpisodeOutcome {
    let (verdict, trajectory) = replay_episode_with(config, episode, true, continued);
    let goal = &episode.start.desired_goal;
    let handling = trajectory
        .as_ref()
        .filter(|_| verdict.verified())
        .map(BlockHandling::of);
    let (failure, unmet) = match (&trajectory, GoalLayout::new(config.n_blocks)) {
        (Some(t), Ok(layout)) if verdict.verified() => {
            let failure = classify(
                layout,
                goal,
                t,
                verdict.success_last_step,
                verdict.success_ever,
            );
            let unmet = failure
                .and(t.steps.last())
                .filter(|s| s.achieved.len() == goal.len())
                .map(|s| UnmetEntries::of(layout, t.goal_kind, &s.achieved, goal));
            (failure, unmet)
        }
        _ => (None, None),
    };
    EpisodeOutcome {
        verdict,
        failure,
        unmet,
        handling,
    }
}
