//! Re-simulation of recorded episodes: a fresh world from the start record, the recorded
//! actions, and a bit-level comparison of every recorded quantity at every step.
//!
//! Nothing here trusts the trace's own summaries: success is recomputed from the replayed
//! states, and the recorded one is only compared against it.

use crate::sim::goals::{self, GoalKind, GoalLayout};
use crate::sim::world::{snapshot_blake3, snapshot_xxh3, ResetKind, World, WorldConfig};
use crate::trace::rollout::{achieved_goal, CONTINUED};
use crate::trace::{pb, Episode, RunHeader};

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
    pub phase: pb::Phase,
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
    /// The world the replay left, for an episode that verified ([`EpisodeVerdict::verified`]):
    /// the only start an episode that continues this one may be restored from.
    #[serde(skip)]
    pub verified_end: Option<VerifiedEnd>,
}

/// The state a verified replay ended in, by the BLAKE3 hash of its snapshot. An episode that
/// continues another starts from a recorded snapshot; the replay restores that snapshot only
/// when it hashes to the verified end of the episode it continues, so the bytes it decodes are
/// bytes the simulator itself produced. A snapshot is never trusted on its own: rapier's
/// internal indices are not checked by [`World::restore`], and one hostile index can make the
/// first step ask for tens of gigabytes (`tests/it/regression.rs`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct VerifiedEnd {
    pub episode_id: u64,
    pub snapshot_blake3: [u8; 32],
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
    /// Whether the episode counts in the success tables: it verified, it evaluated a policy
    /// (an evaluation or demonstration episode) and it has a class.
    pub fn counts_as_evaluation(&self) -> bool {
        self.verified()
            && matches!(self.phase, pb::Phase::Eval | pb::Phase::Demo)
            && !self.goal_class.is_empty()
    }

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
    let config = WorldConfig::from_recorded_json(&header.world_config_json).map_err(|e| {
        ReplayError::WorldConfig {
            reason: e.to_string(),
        }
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

/// Replays one episode that starts from a reset. Stops at the first divergence: after it,
/// nothing downstream would be meaningful. An episode that continues another diverges at its
/// start here: it replays only after the one it continues ([`replay_episode_after`],
/// [`replay_in_order`]).
pub fn replay_episode(config: &WorldConfig, episode: &Episode) -> EpisodeVerdict {
    replay_episode_with(config, episode, false, None).0
}

/// [`replay_episode`] for any episode, given the verified end of the episode it continues
/// (`None` when that one was not replayed, or for an episode that starts from a reset, which
/// ignores it).
pub fn replay_episode_after(
    config: &WorldConfig,
    episode: &Episode,
    continued: Option<VerifiedEnd>,
) -> EpisodeVerdict {
    replay_episode_with(config, episode, false, continued).0
}

/// Replays `episodes` one after another, each continued episode after the one it continues
/// (which must come earlier, as it does in a trace). The verdicts, in the same order.
pub fn replay_in_order(config: &WorldConfig, episodes: &[Episode]) -> Vec<EpisodeVerdict> {
    let mut ends = VerifiedEnds::default();
    episodes
        .iter()
        .map(|ep| {
            let verdict = replay_episode_after(config, ep, ends.of_predecessor(ep));
            ends.record(&verdict);
            verdict
        })
        .collect()
}

/// The verified ends of replayed episodes, by episode id: what a continued episode is checked
/// against. An episode replayed but not verified is recorded as having no verified end.
#[derive(Clone, Debug, Default)]
pub struct VerifiedEnds {
    by_id: std::collections::BTreeMap<u64, Option<VerifiedEnd>>,
}

impl VerifiedEnds {
    /// Records a replayed episode's end (a later episode of the same id replaces it).
    pub fn record(&mut self, verdict: &EpisodeVerdict) {
        self.by_id.insert(verdict.episode_id, verdict.verified_end);
    }

    /// The verified end of the episode `episode` continues, when it has one.
    pub fn of_predecessor(&self, episode: &Episode) -> Option<VerifiedEnd> {
        let id = episode.start.continues_episode?;
        self.by_id.get(&id).copied().flatten()
    }
}

/// [`replay_episode_after`], optionally keeping the re-simulated [`Trajectory`]: with
/// `keep_trajectory` false it returns `None`; with it true the trajectory holds the state after
/// every verified step (none when the episode's start does not replay). The verdict is the same
/// either way.
pub fn replay_episode_with(
    config: &WorldConfig,
    episode: &Episode,
    keep_trajectory: bool,
    continued: Option<VerifiedEnd>,
) -> (EpisodeVerdict, Option<Trajectory>) {
    let mut trajectory = keep_trajectory.then(|| Trajectory {
        goal_kind: goal_kind_of(&episode.start),
        start: None,
        steps: Vec::with_capacity(episode.steps.len()),
    });
    let verdict = replay_into(config, episode, continued, trajectory.as_mut());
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
    continued: Option<VerifiedEnd>,
    mut trajectory: Option<&mut Trajectory>,
) -> EpisodeVerdict {
    let start = &episode.start;
    let kind = goal_kind_of(start);
    let mut verdict = EpisodeVerdict {
        episode_id: start.episode_id,
        phase: pb::Phase::of(start.phase),
        goal_kind: kind.name().to_string(),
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
        verified_end: None,
    };
    let replayed = (|| {
        let (mut world, layout) = rebuild_start(config, start, kind, continued)?;
        let desired = &start.desired_goal;
        if let Some(trajectory) = trajectory.as_deref_mut() {
            trajectory.start = Some(score(&world, kind, layout, desired).kept(&world));
        }
        // The replayed observation, rebuilt into one buffer every step.
        let mut observation = vec![0.0; config.obs_len()];
        for (t, step) in episode.steps.iter().enumerate() {
            let scored = replay_step(
                &mut world,
                kind,
                layout,
                start,
                (step, t as u32),
                &mut observation,
            )?;
            verdict.success_last_step = scored.success;
            verdict.success_ever |= scored.success;
            verdict.final_reward = scored.reward;
            verdict.steps_verified = t as u32 + 1;
            if let Some(trajectory) = trajectory.as_deref_mut() {
                trajectory.steps.push(scored.kept(&world));
            }
        }
        verdict.final_positions = world.block_positions();
        check_end(episode, &verdict)?;
        Ok(world)
    })();
    match replayed {
        Ok(world) if verdict.complete => {
            verdict.verified_end = Some(VerifiedEnd {
                episode_id: start.episode_id,
                snapshot_blake3: world.state_hash(),
            })
        }
        Ok(_) => {}
        Err(divergence) => verdict.divergence = Some(divergence),
    }
    verdict
}

/// A divergence of the episode `start` describes.
fn diverge(
    start: &pb::EpisodeStart,
    step: Option<u32>,
    quantity: impl Into<String>,
    recorded: impl Into<String>,
    replayed: impl Into<String>,
) -> Divergence {
    Divergence {
        episode_id: start.episode_id,
        step,
        quantity: quantity.into(),
        recorded: recorded.into(),
        replayed: replayed.into(),
    }
}

/// Stage 1: the world the start record describes. Its snapshot must be the reset its seed
/// gives, byte for byte, and the replay then steps that rebuilt reset (that a restored reset
/// steps on identically is `sim::world`'s contract, tested there). An episode that continues
/// from another one's end is restored from its snapshot only when the snapshot hashes to
/// `continued`, the verified end of the episode it continues ([`VerifiedEnd`]): a snapshot
/// from the trace alone is never decoded. The goal and the first observation must match.
fn rebuild_start(
    config: &WorldConfig,
    start: &pb::EpisodeStart,
    kind: GoalKind,
    continued: Option<VerifiedEnd>,
) -> Result<(World, GoalLayout), Divergence> {
    let at_start = |quantity: &str, recorded: String, replayed: String| {
        diverge(start, None, quantity, recorded, replayed)
    };
    let layout = GoalLayout::new(config.n_blocks)
        .map_err(|e| at_start("world", e.to_string(), String::new()))?;
    let world = if start.reset_kind == CONTINUED {
        // No reset to rebuild: the episode starts where an earlier one ended, and only that
        // one's verified replay vouches for the snapshot.
        let Some(previous) = start.continues_episode else {
            return Err(at_start(
                "continued episode",
                "no continues_episode".into(),
                "the episode it continues".into(),
            ));
        };
        let end = continued
            .filter(|end| end.episode_id == previous)
            .ok_or_else(|| {
                at_start(
                    "continued episode's start",
                    format!("the end of episode {previous}"),
                    format!(
                        "no verified end of episode {previous} before it (not in the trace, or it \
                     did not verify), so its snapshot is not restored"
                    ),
                )
            })?;
        let snapshot_hash = snapshot_blake3(&start.initial_snapshot);
        if snapshot_hash != end.snapshot_blake3 {
            return Err(at_start(
                "initial snapshot against the replayed end of the continued episode (hash)",
                crate::hex(&snapshot_hash[..8], ""),
                crate::hex(&end.snapshot_blake3[..8], ""),
            ));
        }
        let world = World::restore(&start.initial_snapshot)
            .map_err(|e| at_start("initial snapshot", "a world".into(), e.to_string()))?;
        if world.config() != config {
            return Err(at_start(
                "initial snapshot's world configuration",
                format!("{:?}", world.config()),
                format!("{config:?}"),
            ));
        }
        world
    } else {
        if let Some(id) = start.continues_episode {
            return Err(at_start(
                "continues_episode",
                id.to_string(),
                format!("none for reset kind {:?}", start.reset_kind),
            ));
        }
        let reset_kind = ResetKind::parse(&start.reset_kind).ok_or_else(|| {
            at_start(
                "reset kind",
                start.reset_kind.clone(),
                "a known reset kind".into(),
            )
        })?;
        let fresh = World::new(config, reset_kind, start.reset_seed)
            .map_err(|e| at_start("reset", start.reset_kind.clone(), e.to_string()))?;
        let fresh_snapshot = fresh.snapshot();
        if fresh_snapshot != start.initial_snapshot {
            let h = |b: &[u8]| crate::hex(&blake3::hash(b).as_bytes()[..8], "");
            return Err(at_start(
                "initial snapshot (hash)",
                h(&start.initial_snapshot),
                h(&fresh_snapshot),
            ));
        }
        // The recorded snapshot is this world's, byte for byte (a snapshot holds the whole
        // evolving state, the configuration included): it steps on as its restoration would,
        // without decoding the snapshot again.
        fresh
    };
    let goal_len = layout.goal_len(kind);
    if start.desired_goal.len() != goal_len {
        return Err(at_start(
            "desired goal length",
            start.desired_goal.len().to_string(),
            goal_len.to_string(),
        ));
    }
    if let Some((q, a, b)) = first_float_difference(
        "initial observation",
        &start.initial_observation,
        &world.observation(),
    ) {
        return Err(diverge(start, None, q, a, b));
    }
    Ok((world, layout))
}

/// The goal's view of a replayed state: the blocks, the achieved goal, the reward and success.
struct Scored {
    blocks: Vec<[f32; 3]>,
    achieved: Vec<f32>,
    reward: f32,
    success: bool,
}

/// The world now, scored against the desired goal.
fn score(world: &World, kind: GoalKind, layout: GoalLayout, desired: &[f32]) -> Scored {
    let blocks = world.block_positions();
    let achieved = achieved_goal(kind, layout, &blocks);
    Scored {
        reward: goals::reward(kind, layout, &achieved, desired),
        success: goals::success(kind, layout, &achieved, desired),
        blocks,
        achieved,
    }
}

impl Scored {
    /// What a trajectory keeps of this state (with the gripper and the block rotations).
    fn kept(self, world: &World) -> TrajectoryStep {
        TrajectoryStep {
            blocks: self.blocks,
            grip: world.grip_position(),
            fingers: world.finger_openings(),
            achieved: self.achieved,
            rotations: world.block_rotations(),
            reward: self.reward,
        }
    }
}

/// Stage 2, one control step: the recorded action applied, then every recorded quantity
/// compared bit for bit in the order it was computed (world hash, observation, achieved goal,
/// reward). The replayed state, scored.
fn replay_step(
    world: &mut World,
    kind: GoalKind,
    layout: GoalLayout,
    start: &pb::EpisodeStart,
    (step, t): (&pb::Step, u32),
    observation: &mut [f32],
) -> Result<Scored, Divergence> {
    let at = |quantity: &str, recorded: String, replayed: String| {
        diverge(start, Some(t), quantity, recorded, replayed)
    };
    if step.t != t || step.episode_id != start.episode_id {
        return Err(at(
            "step index",
            format!("{}:{}", step.episode_id, step.t),
            format!("{}:{t}", start.episode_id),
        ));
    }
    let action: [f32; 4] = step
        .action
        .as_slice()
        .try_into()
        .map_err(|_| at("action length", step.action.len().to_string(), "4".into()))?;
    world.step(action);
    // The hash the step was recorded with: XXH3 now, blake3 in traces written before it.
    let recorded = WorldHash::of_step(step);
    let matches = match recorded {
        WorldHash::Xxh3(bytes) => bytes == world.state_xxh3(),
        WorldHash::Blake3(bytes) => bytes == world.state_hash(),
    };
    if !matches {
        return Err(at(
            "world hash",
            crate::hex(recorded.bytes(), ""),
            crate::hex(&recorded.of_bytes(&world.snapshot()), ""),
        ));
    }
    let float_difference = |name: &str, recorded: &[f32], replayed: &[f32]| {
        first_float_difference(name, recorded, replayed).map(|(q, a, b)| at(&q, a, b))
    };
    world.observation_into(observation);
    if let Some(d) = float_difference("observation", &step.observation, observation) {
        return Err(d);
    }
    let scored = score(world, kind, layout, &start.desired_goal);
    if let Some(d) = float_difference("achieved goal", &step.achieved_goal, &scored.achieved) {
        return Err(d);
    }
    let recorded_reward = step.reward.unwrap_or(f32::NAN);
    if recorded_reward.to_bits() != scored.reward.to_bits() {
        return Err(at(
            "reward",
            float_repr(recorded_reward),
            float_repr(scored.reward),
        ));
    }
    Ok(scored)
}

/// Stage 3: the end record against the replay (its step count and both successes).
fn check_end(episode: &Episode, verdict: &EpisodeVerdict) -> Result<(), Divergence> {
    let Some(end) = &episode.end else {
        return Ok(());
    };
    let at_end = |quantity: &str, recorded: String, replayed: String| {
        Err(diverge(&episode.start, None, quantity, recorded, replayed))
    };
    if end.steps != verdict.steps_recorded {
        return at_end(
            "end record step count",
            end.steps.to_string(),
            verdict.steps_recorded.to_string(),
        );
    }
    if end.success_last_step != verdict.success_last_step {
        return at_end(
            "success at the last step",
            end.success_last_step.to_string(),
            verdict.success_last_step.to_string(),
        );
    }
    if end.success_ever != verdict.success_ever {
        return at_end(
            "success at any step",
            end.success_ever.to_string(),
            verdict.success_ever.to_string(),
        );
    }
    Ok(())
}

/// A step's recorded world hash; the field it came in says which hash of the world's
/// snapshot it is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WorldHash<'a> {
    /// `world_xxh3`: XXH3-128 of the snapshot, big-endian.
    Xxh3(&'a [u8]),
    /// `world_hash`: blake3 of the snapshot, in traces written before `world_xxh3` (and what
    /// a step with neither field is compared as, so that it fails as a mismatch).
    Blake3(&'a [u8]),
}

impl<'a> WorldHash<'a> {
    pub fn of_step(step: &'a pb::Step) -> WorldHash<'a> {
        if step.world_xxh3.is_empty() {
            WorldHash::Blake3(&step.world_hash)
        } else {
            WorldHash::Xxh3(&step.world_xxh3)
        }
    }

    /// The recorded bytes.
    pub fn bytes(self) -> &'a [u8] {
        match self {
            WorldHash::Xxh3(b) | WorldHash::Blake3(b) => b,
        }
    }

    /// The same hash of other snapshot bytes.
    pub fn of_bytes(self, snapshot: &[u8]) -> Vec<u8> {
        match self {
            WorldHash::Xxh3(_) => snapshot_xxh3(snapshot).to_vec(),
            WorldHash::Blake3(_) => snapshot_blake3(snapshot).to_vec(),
        }
    }

    /// The hash with its bytes copied, to keep past the step it came from.
    pub fn to_owned_hash(self) -> OwnedWorldHash {
        match self {
            WorldHash::Xxh3(b) => OwnedWorldHash::Xxh3(b.to_vec()),
            WorldHash::Blake3(b) => OwnedWorldHash::Blake3(b.to_vec()),
        }
    }
}

/// A [`WorldHash`] that owns its bytes.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum OwnedWorldHash {
    Xxh3(Vec<u8>),
    Blake3(Vec<u8>),
}

impl OwnedWorldHash {
    pub fn as_hash(&self) -> WorldHash<'_> {
        match self {
            OwnedWorldHash::Xxh3(b) => WorldHash::Xxh3(b),
            OwnedWorldHash::Blake3(b) => WorldHash::Blake3(b),
        }
    }
}

/// What a continued episode must find of the episode it continues: its last step's world hash
/// (the field it came in: `world_xxh3`, or `world_hash` in older traces), its reset seed and its
/// goal.
#[derive(Clone, Debug, PartialEq)]
pub struct ChainLink {
    pub last_world_hash: OwnedWorldHash,
    pub reset_seed: u64,
    pub goal_key: u64,
}

impl ChainLink {
    /// The link an episode offers to one that continues it (`None` without steps).
    pub fn of(episode: &Episode) -> Option<ChainLink> {
        Some(ChainLink {
            last_world_hash: WorldHash::of_step(episode.steps.last()?).to_owned_hash(),
            reset_seed: episode.start.reset_seed,
            goal_key: goal_key(&episode.start.desired_goal),
        })
    }
}

/// Checks a continued episode against the episode it continues, when the trace holds it: the
/// start snapshot must be that episode's final state (its last recorded world hash is the
/// same hash of the snapshot), with the same reset seed and goal. `None` when it holds, when the
/// episode does not continue another, or when that one is not in the trace (training traces
/// hold whole cycles, so it is there when the trace is whole).
pub fn check_continuation(episode: &Episode, previous: Option<&ChainLink>) -> Option<Divergence> {
    let start = &episode.start;
    start.continues_episode?;
    let previous = previous?;
    let at_start = |quantity: &str, recorded: String, replayed: String| {
        Some(diverge(start, None, quantity, recorded, replayed))
    };
    let recorded = previous.last_world_hash.as_hash();
    let snapshot_hash = recorded.of_bytes(&start.initial_snapshot);
    if snapshot_hash != recorded.bytes() {
        let recorded = recorded.bytes();
        return at_start(
            "initial snapshot against the continued episode's end (hash)",
            crate::hex(&snapshot_hash[..8], ""),
            crate::hex(&recorded[..recorded.len().min(8)], ""),
        );
    }
    if start.reset_seed != previous.reset_seed {
        return at_start(
            "reset seed against the continued episode's",
            start.reset_seed.to_string(),
            previous.reset_seed.to_string(),
        );
    }
    if goal_key(&start.desired_goal) != previous.goal_key {
        return at_start(
            "desired goal against the continued episode's",
            "another goal".into(),
            "the same goal".into(),
        );
    }
    None
}
