//! The replay buffer: whole episodes, so hindsight relabelling can look into an episode's
//! future. One buffer per worker; when full, a new episode replaces a random stored one.

use crate::sim::rng::Rng;

/// One stored episode of `steps` transitions.
#[derive(Clone, Debug, PartialEq)]
pub struct StoredEpisode {
    /// `steps + 1` observations, row-major (`obs[t]` before step t, `obs[steps]` the last).
    pub obs: Vec<f32>,
    /// `steps + 1` achieved goals, as `obs`.
    pub achieved: Vec<f32>,
    /// `steps` actions of 4 values.
    pub actions: Vec<f32>,
    /// The goal the episode pursued.
    pub goal: Vec<f32>,
    pub steps: usize,
    /// The goal's curriculum class (continuous goals: the stack size class; 0 otherwise),
    /// which replay batches may draw by.
    pub class: usize,
}

/// Sizes every stored episode must have.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct EpisodeShape {
    pub obs_len: usize,
    pub goal_len: usize,
    pub action_len: usize,
    pub steps: usize,
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum BufferError {
    #[error("episode field {field} has {found} values, the buffer stores {expected}")]
    Shape {
        field: &'static str,
        expected: usize,
        found: usize,
    },
    #[error("the buffer is empty")]
    Empty,
}

impl StoredEpisode {
    fn check(&self, shape: &EpisodeShape) -> Result<(), BufferError> {
        let want = [
            ("obs", (shape.steps + 1) * shape.obs_len, self.obs.len()),
            (
                "achieved",
                (shape.steps + 1) * shape.goal_len,
                self.achieved.len(),
            ),
            (
                "actions",
                shape.steps * shape.action_len,
                self.actions.len(),
            ),
            ("goal", shape.goal_len, self.goal.len()),
            ("steps", shape.steps, self.steps),
        ];
        for (field, expected, found) in want {
            if expected != found {
                return Err(BufferError::Shape {
                    field,
                    expected,
                    found,
                });
            }
        }
        Ok(())
    }

    /// Observation before step `t` (`t == steps` gives the last one).
    pub fn obs_at(&self, t: usize, obs_len: usize) -> &[f32] {
        &self.obs[t * obs_len..(t + 1) * obs_len]
    }

    /// Achieved goal before step `t` (`t == steps` gives the last one).
    pub fn achieved_at(&self, t: usize, goal_len: usize) -> &[f32] {
        &self.achieved[t * goal_len..(t + 1) * goal_len]
    }

    pub fn action_at(&self, t: usize, action_len: usize) -> &[f32] {
        &self.actions[t * action_len..(t + 1) * action_len]
    }
}

/// Episodes in insertion order until full, then random replacement.
#[derive(Clone, Debug)]
pub struct ReplayBuffer {
    shape: EpisodeShape,
    capacity_episodes: usize,
    episodes: Vec<StoredEpisode>,
    /// Episodes ever stored (the replacement draws depend on it only through `rng`).
    stored_total: u64,
}

impl ReplayBuffer {
    /// A buffer for `capacity_episodes` episodes (1e6 transitions = 5000 episodes of
    /// 200 steps per worker; docs/learning.md#replay-buffer).
    pub fn new(shape: EpisodeShape, capacity_episodes: usize) -> ReplayBuffer {
        ReplayBuffer {
            shape,
            capacity_episodes: capacity_episodes.max(1),
            episodes: Vec::new(),
            stored_total: 0,
        }
    }

    pub fn shape(&self) -> EpisodeShape {
        self.shape
    }

    pub fn len(&self) -> usize {
        self.episodes.len()
    }

    pub fn is_empty(&self) -> bool {
        self.episodes.is_empty()
    }

    /// Transitions held.
    pub fn transitions(&self) -> usize {
        self.episodes.len() * self.shape.steps
    }

    pub fn stored_total(&self) -> u64 {
        self.stored_total
    }

    pub fn episode(&self, i: usize) -> &StoredEpisode {
        &self.episodes[i]
    }

    /// A buffer holding `episodes` (in slot order) after `stored_total` stores: a
    /// checkpoint's buffer.
    pub fn from_parts(
        shape: EpisodeShape,
        capacity_episodes: usize,
        episodes: Vec<StoredEpisode>,
        stored_total: u64,
    ) -> Result<ReplayBuffer, BufferError> {
        for e in &episodes {
            e.check(&shape)?;
        }
        Ok(ReplayBuffer {
            shape,
            capacity_episodes: capacity_episodes.max(1),
            episodes,
            stored_total,
        })
    }

    /// Stores an episode; when full, it replaces a stored episode drawn uniformly from `rng`.
    pub fn store(&mut self, episode: StoredEpisode, rng: &mut Rng) -> Result<(), BufferError> {
        episode.check(&self.shape)?;
        if self.episodes.len() < self.capacity_episodes {
            self.episodes.push(episode);
        } else {
            let slot = rng.index(self.episodes.len());
            self.episodes[slot] = episode;
        }
        self.stored_total += 1;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn toy_episode(shape: EpisodeShape, tag: f32) -> StoredEpisode {
        StoredEpisode {
            obs: vec![tag; (shape.steps + 1) * shape.obs_len],
            achieved: vec![tag; (shape.steps + 1) * shape.goal_len],
            actions: vec![tag; shape.steps * shape.action_len],
            goal: vec![tag; shape.goal_len],
            steps: shape.steps,
            class: 0,
        }
    }

    const SHAPE: EpisodeShape = EpisodeShape {
        obs_len: 3,
        goal_len: 2,
        action_len: 4,
        steps: 5,
    };

    #[test]
    fn fills_then_replaces_at_random() {
        let mut buffer = ReplayBuffer::new(SHAPE, 3);
        let mut rng = Rng::new(1);
        for i in 0..10 {
            buffer
                .store(toy_episode(SHAPE, i as f32), &mut rng)
                .unwrap();
        }
        assert_eq!(buffer.len(), 3);
        assert_eq!(buffer.transitions(), 15);
        assert_eq!(buffer.stored_total(), 10);
    }

    #[test]
    fn wrong_shape_is_refused_with_the_field() {
        let mut buffer = ReplayBuffer::new(SHAPE, 3);
        let mut e = toy_episode(SHAPE, 0.0);
        e.goal.push(1.0);
        assert_eq!(
            buffer.store(e, &mut Rng::new(0)),
            Err(BufferError::Shape {
                field: "goal",
                expected: 2,
                found: 3
            })
        );
    }
}
