//! Re-simulation of recorded episodes: a fresh world from the start record, the recorded
//! actions, and a bit-level comparison of every recorded quantity at every step.
//!
//! Nothing here trusts the trace's own summaries: success is recomputed from the replayed
//! states, and the recorded one is only compared against it.

use crate::sim::goals::{self, GoalKind, GoalLayout};
use crate::trace::rollout::achieved_goal;
use crate::trace::{pb, Episode, RunHeader};
use crate::sim::world::{ResetKind, World, WorldConfig};

/// Where a replay first parted from the recording.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Divergence {
    pub episode_id: u64,
    /// Control step (0-based); `None` for the episode's start.
    pub step: Option<u32>,
    /// What differs, e.g. "world hash", "observation[17]", "reward".
    pub quantity: String,
    pub recorded: String,
    pub replayed: String,
}

impl std::fmt::Display for Divergence {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.step {
            Some(t) => write!(
                f,
                "episode {} step {}: {} recorded {} replayed {}",
                self.episode_id, t, self.quantity, self.recorded, self.replayed
            ),
            None => write!(
                f,
                "episode {} start: {} recorded {} replayed {}",
                self.episode_id, self.quantity, self.recorded, self.replayed
            ),
        }
    }
}

/// The result of replaying one episode.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct EpisodeVerdict {
    pub episode_id: u64,
    pub phase: String,
    pub goal_kind: String,
    pub goal_class: String,
    pub policy: String,
    pub epoch: u32,
    pub steps_recorded: u32,
    /// Steps whose every quantity matched bit for bit, from the start.
    pub steps_verified: u32,
    /// Whether the trace holds the episode's end record.
    pub complete: bool,
    pub divergence: Option<Divergence>,
    /// Success at the last step and at any step, from the replayed states.
    pub success_last_step: bool,
    pub success_ever: bool,
    /// What the end record says (absent for an incomplete episode).
    pub recorded_success_last_step: Option<bool>,
    pub recorded_success_ever: Option<bool>,
    /// Reward at the last replayed step.
    pub final_reward: f32,
    /// Block positions after the last replayed step (m).
    #[serde(skip)]
    pub final_positions: Vec<[f32; 3]>,
    /// A hash of the desired goal's bits ([`goal_key`]): equal for episodes with the same goal.
    #[serde(skip)]
    pub goal_key: u64,
}

/// A 64-bit hash of a goal's float bits: two episodes have the same goal exactly when their
/// keys match (up to hash collisions).
pub fn goal_key(goal: &[f32]) -> u64 {
    let mut h = blake3::Hasher::new();
    for v in goal {
        h.update(&v.to_bits().to_le_bytes());
    }
    let b = h.finalize();
    u64::from_le_bytes(b.as_bytes()[..8].try_into().expect("8 bytes"))
}

impl EpisodeVerdict {
    /// Every recorded step replayed bit-exactly and the episode is complete.
    pub fn verified(&self) -> bool {
        self.complete && self.divergence.is_none()
    }
}

/// The re-simulated state after one control step: what failure analysis reads.
#[derive(Clone, Debug, PartialEq)]
pub struct TrajectoryStep {
    /// Block centres (m), block i at index i.
    pub blocks: Vec<[f32; 3]>,
    /// The grip point (m).
    pub grip: [f32; 3],
    /// Opening of each finger (m), 0 closed, 0.05 fully open.
    pub fingers: [f32; 2],
    /// The achieved goal (semantic or continuous, as the episode's goal).
    pub achieved: Vec<f32>,
    /// Block orientations, unit quaternions [x, y, z, w], block i at index i.
    pub rotations: Vec<[f32; 4]>,
    /// The reward recomputed from `achieved` and the episode's desired goal.
    pub reward: f32,
}

/// Every re-simulated state of an episode, one per verified step, in step order. Kept only on
/// request ([`replay_episode_with`]); after a divergence it ends at the last step that
/// replayed bit for bit.
#[derive(Clone, Debug, PartialEq)]
pub struct Trajectory {
    /// The kind of the achieved goals in `steps`.
    pub goal_kind: GoalKind,
    /// The state the episode starts from, before its first action (`None` when the start did
    /// not replay).
    pub start: Option<TrajectoryStep>,
    pub steps: Vec<TrajectoryStep>,
}

/// Why a trace cannot be replayed at all.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error("run header's world configuration does not parse: {reason}")]
    WorldConfig { reason: String },
    #[error("run header says {header} blocks, its world configuration {config}")]
    BlockMismatch { header: u32, config: usize },
}

/// The world configuration a trace was recorded with.
pub fn world_config(header: &RunHeader) -> Result<WorldConfig, ReplayError> {
    let config: WorldConfig =
        serde_json::from_str(&header.world_config_json).map_err(|e| ReplayError::WorldConfig {
            reason: e.to_string(),
        })?;
    config.validate().map_err(|e| ReplayError::WorldConfig {
        reason: e.to_string(),
    })?;
    if config.n_blocks != header.n_blocks as usize {
        return Err(ReplayError::BlockMismatch {
            header: header.n_blocks,
            config: config.n_blocks,
        });
    }
    Ok(config)
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn float_repr(v: f32) -> String {
    format!("{v:?} (0x{:08x})", v.to_bits())
}

/// The first index where two float vectors differ in their bits, with a description.
fn first_float_difference(
    name: &str,
    recorded: &[f32],
    replayed: &[f32],
) -> Option<(String, String, String)> {
    if recorded.len() != replayed.len() {
        return Some((
            format!("{name} length"),
            recorded.len().to_string(),
            replayed.len().to_string(),
        ));
    }
    recorded
        .iter()
        .zip(replayed)
        .position(|(a, b)| a.to_bits() != b.to_bits())
        .map(|i| {
            (
                format!("{name}[{i}]"),
                float_repr(recorded[i]),
                float_repr(replayed[i]),
            )
        })
}

/// The trace's phase enum as the reports name it: `train`, `eval`, `demo`, `self-eval`.
pub fn phase_name(phase: i32) -> &'static str {
    match pb::Phase::try_from(phase) {
        Ok(pb::Phase::Train) => "train",
        Ok(pb::Phase::Eval) => "eval",
        Ok(pb::Phase::Demo) => "demo",
        Ok(pb::Phase::SelfEval) => "self-eval",
        _ => "unspecified",
    }
}

/// Replays one episode. Stops at the first divergence: after it, nothing downstream would be
/// meaningful.
pub fn replay_episode(config: &WorldConfig, episode: &Episode) -> EpisodeVerdict {
    replay_episode_with(config, episode, false).0
}

/// [`replay_episode`], optionally keeping the re-simulated [`Trajectory`]: with
/// `keep_trajectory` false it does exactly what `replay_episode` does and returns `None`; with
/// it true the trajectory holds the state after every verified step (none when the episode's
/// start does not replay). The verdict is the same either way.
pub fn replay_episode_with(
    config: &WorldConfig,
    episode: &Episode,
    keep_trajectory: bool,
) -> (EpisodeVerdict, Option<Trajectory>) {
    let mut trajectory = keep_trajectory.then(|| Trajectory {
        goal_kind: goal_kind_of(&episode.start),
        start: None,
        steps: Vec::with_capacity(episode.steps.len()),
    });
    let verdict = replay_into(config, episode, trajectory.as_mut());
    (verdict, trajectory)
}

fn goal_kind_of(start: &pb::EpisodeStart) -> GoalKind {
    match pb::GoalKind::try_from(start.goal_kind) {
        Ok(pb::GoalKind::Continuous) => GoalKind::Continuous,
        _ => GoalKind::Semantic,
    }
}

/// The replay itself, pushing every verified step's state onto `trajectory` when there is one.
fn replay_into(
    config: &WorldConfig,
    episode: &Episode,
    mut trajectory: Option<&mut Trajectory>,
) -> EpisodeVerdict {
    let start = &episode.start;
    let kind = goal_kind_of(start);
    let mut verdict = EpisodeVerdict {
        episode_id: start.episode_id,
        phase: phase_name(start.phase).to_string(),
        goal_kind: kind.as_str().to_string(),
        goal_class: start.goal_class.clone(),
        policy: start.policy.clone(),
        epoch: start.epoch,
        steps_recorded: episode.steps.len() as u32,
        steps_verified: 0,
        complete: episode.end.is_some(),
        divergence: None,
        success_last_step: false,
        success_ever: false,
        recorded_success_last_step: episode.end.as_ref().map(|e| e.success_last_step),
        recorded_success_ever: episode.end.as_ref().map(|e| e.success_ever),
        final_reward: 0.0,
        final_positions: Vec::new(),
        goal_key: goal_key(&start.desired_goal),
    };
    let diverge =
        |step: Option<u32>, quantity: String, recorded: String, replayed: String| Divergence {
            episode_id: start.episode_id,
            step,
            quantity,
            recorded,
            replayed,
        };
    let layout = match GoalLayout::new(config.n_blocks) {
        Ok(l) => l,
        Err(e) => {
            verdict.divergence = Some(diverge(None, "world".into(), e.to_string(), String::new()));
            return verdict;
        }
    };
    // The recorded snapshot must be the reset that its seed describes, and it must restore.
    let Some(reset_kind) = ResetKind::parse(&start.reset_kind) else {
        verdict.divergence = Some(diverge(
            None,
            "reset kind".into(),
            start.reset_kind.clone(),
            "a known reset kind".into(),
        ));
        return verdict;
    };
    let fresh = match World::new(config, reset_kind, start.reset_seed) {
        Ok(w) => w,
        Err(e) => {
            verdict.divergence = Some(diverge(
                None,
                "reset".into(),
                start.reset_kind.clone(),
                e.to_string(),
            ));
            return verdict;
        }
    };
    let fresh_snapshot = fresh.snapshot();
    if fresh_snapshot != start.initial_snapshot {
        let h = |b: &[u8]| hex(&blake3::hash(b).as_bytes()[..8]);
        verdict.divergence = Some(diverge(
            None,
            "initial snapshot (hash)".into(),
            h(&start.initial_snapshot),
            h(&fresh_snapshot),
        ));
        return verdict;
    }
    let mut world = match World::restore(&start.initial_snapshot) {
        Ok(w) => w,
        Err(e) => {
            verdict.divergence = Some(diverge(
                None,
                "initial snapshot".into(),
                "a world".into(),
                e.to_string(),
            ));
            return verdict;
        }
    };
    let goal_len = layout.goal_len(kind);
    if start.desired_goal.len() != goal_len {
        verdict.divergence = Some(diverge(
            None,
            "desired goal length".into(),
            start.desired_goal.len().to_string(),
            goal_len.to_string(),
        ));
        return verdict;
    }
    if let Some((q, a, b)) = first_float_difference(
        "initial observation",
        &start.initial_observation,
        &world.observation(),
    ) {
        verdict.divergence = Some(diverge(None, q, a, b));
        return verdict;
    }
    let desired = &start.desired_goal;
    let mut positions = world.block_positions();
    if let Some(trajectory) = trajectory.as_deref_mut() {
        let achieved = achieved_goal(kind, layout, &positions);
        trajectory.start = Some(TrajectoryStep {
            blocks: positions.clone(),
            grip: world.grip_position(),
            fingers: world.finger_openings(),
            reward: goals::reward(kind, layout, &achieved, desired),
            achieved,
            rotations: world.block_rotations(),
        });
    }
    for (t, step) in episode.steps.iter().enumerate() {
        let t = t as u32;
        if step.t != t || step.episode_id != start.episode_id {
            verdict.divergence = Some(diverge(
                Some(t),
                "step index".into(),
                format!("{}:{}", step.episode_id, step.t),
                format!("{}:{t}", start.episode_id),
            ));
            return verdict;
        }
        if step.action.len() != 4 {
            verdict.divergence = Some(diverge(
                Some(t),
                "action length".into(),
                step.action.len().to_string(),
                "4".into(),
            ));
            return verdict;
        }
        world.step([
            step.action[0],
            step.action[1],
            step.action[2],
            step.action[3],
        ]);
        positions = world.block_positions();
        let hash = world.state_hash();
        if step.world_hash != hash {
            verdict.divergence = Some(diverge(
                Some(t),
                "world hash".into(),
                hex(&step.world_hash),
                hex(&hash),
            ));
            return verdict;
        }
        if let Some((q, a, b)) =
            first_float_difference("observation", &step.observation, &world.observation())
        {
            verdict.divergence = Some(diverge(Some(t), q, a, b));
            return verdict;
        }
        let achieved = achieved_goal(kind, layout, &positions);
        if let Some((q, a, b)) =
            first_float_difference("achieved goal", &step.achieved_goal, &achieved)
        {
            verdict.divergence = Some(diverge(Some(t), q, a, b));
            return verdict;
        }
        let reward = goals::reward(kind, layout, &achieved, desired);
        let recorded_reward = step.reward.unwrap_or(f32::NAN);
        if recorded_reward.to_bits() != reward.to_bits() {
            verdict.divergence = Some(diverge(
                Some(t),
                "reward".into(),
                float_repr(recorded_reward),
                float_repr(reward),
            ));
            return verdict;
        }
        let success = goals::success(kind, layout, &achieved, desired);
        verdict.success_last_step = success;
        verdict.success_ever |= success;
        verdict.final_reward = reward;
        verdict.steps_verified = t + 1;
        if let Some(trajectory) = trajectory.as_deref_mut() {
            trajectory.steps.push(TrajectoryStep {
                blocks: positions.clone(),
                grip: world.grip_position(),
                fingers: world.finger_openings(),
                achieved,
                rotations: world.block_rotations(),
                reward,
            });
        }
    }
    verdict.final_positions = positions;
    if let Some(end) = &episode.end {
        if end.steps != verdict.steps_recorded {
            verdict.divergence = Some(diverge(
                None,
                "end record step count".into(),
                end.steps.to_string(),
                verdict.steps_recorded.to_string(),
            ));
        } else if end.success_last_step != verdict.success_last_step {
            verdict.divergence = Some(diverge(
                None,
                "success at the last step".into(),
                end.success_last_step.to_string(),
                verdict.success_last_step.to_string(),
            ));
        } else if end.success_ever != verdict.success_ever {
            verdict.divergence = Some(diverge(
                None,
                "success at any step".into(),
                end.success_ever.to_string(),
                verdict.success_ever.to_string(),
            ));
        }
    }
    verdict
}
