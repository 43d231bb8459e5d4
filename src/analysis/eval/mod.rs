//! Analysis of replayed episodes: what the re-simulated states say beyond the verdict.
//!
//! [`evaluate_episode`] replays an episode keeping its trajectory and, for a verified failure,
//! names its kind ([`failure::classify`]). Only verified episodes are classified: after a
//! divergence the replayed states are no longer the recorded episode's.

pub mod cases;
pub mod failure;

pub use failure::{classify, FailureKind};

use crate::analysis::replay::{replay_episode_with, EpisodeVerdict};
use crate::sim::goals::GoalLayout;
use crate::sim::world::WorldConfig;
use crate::trace::Episode;

/// One episode's replay verdict and, for a verified failure, its kind.
#[derive(Clone, Debug, PartialEq)]
pub struct EpisodeOutcome {
    pub verdict: EpisodeVerdict,
    /// `None` for a success, and for an episode that did not verify.
    pub failure: Option<FailureKind>,
}

/// Replays `episode` keeping its trajectory, classifies it if it verified and failed, and drops
/// the trajectory. Keeping it costs a small fraction of the replay (the states are copied out
/// of a world that is stepped anyway), so every episode is replayed once.
pub fn evaluate_episode(config: &WorldConfig, episode: &Episode) -> EpisodeOutcome {
    let (verdict, trajectory) = replay_episode_with(config, episode, true);
    let failure = match (&trajectory, GoalLayout::new(config.n_blocks)) {
        (Some(t), Ok(layout)) if verdict.verified() => classify(
            layout,
            &episode.start.desired_goal,
            t,
            verdict.success_last_step,
            verdict.success_ever,
        ),
        _ => None,
    };
    EpisodeOutcome { verdict, failure }
}
