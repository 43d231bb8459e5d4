//! Analysis of replayed episodes: what the re-simulated states say beyond the verdict.
//!
//! [`evaluate_episode`] replays an episode keeping its trajectory and, for a verified failure,
//! names its kind ([`failure::classify`]). Only verified episodes are classified: after a
//! divergence the replayed states are no longer the recorded episode's.

pub mod cases;
pub mod failure;

pub use failure::{classify, FailureKind, UnmetEntries};

use crate::analysis::replay::{replay_episode_with, EpisodeVerdict, VerifiedEnd};
use crate::sim::goals::GoalLayout;
use crate::sim::world::WorldConfig;
use crate::trace::Episode;

/// One episode's replay verdict and, for a verified failure, its kind.
#[derive(Clone, Debug, PartialEq)]
pub struct EpisodeOutcome {
    pub verdict: EpisodeVerdict,
    /// `None` for a success, and for an episode that did not verify.
    pub failure: Option<FailureKind>,
    /// A verified failure's goal entries unmet at its last step, by kind.
    pub unmet: Option<UnmetEntries>,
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
    }
}
