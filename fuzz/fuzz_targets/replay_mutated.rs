//! The replay of a decoded episode whose fields are mutated: actions (any bits, NaN and
//! infinities included), snapshot bytes, the world configuration, goal vectors, step counts
//! and order, the reset's seed and kind, the episode it continues. The replay must report a
//! verdict (verified, or the first divergence) for any of them: never a panic, a hang or an
//! unbounded allocation. An episode made to continue another is replayed after the fixture's
//! verified ends, as a report replays it. After the replay, the episode's reset is rebuilt and
//! stepped with the mutated actions, so hostile actions reach the physics beyond the first
//! divergence. (A mutated snapshot is never restored directly: the replay decodes only
//! snapshots that hash to a verified end, and `World::restore` makes no promise for others.)
#![no_main]

use std::sync::OnceLock;

use arbitrary::Arbitrary;
use autotelic::analysis::replay::{
    replay_episode_after, replay_in_order, world_config, VerifiedEnds,
};
use autotelic::sim::world::{ResetKind, World};
use autotelic::trace::{read_trace, Episode, RunHeader};
use libfuzzer_sys::fuzz_target;

/// The episodes mutated: a committed fixture (two-block stacks, scripted).
static FIXTURE: &[u8] = include_bytes!("../../fixtures/s2-bottom-up.mcap");

/// The fixture's header, episodes and their verified ends (what an episode edited to continue
/// one of them is checked against).
fn fixture() -> &'static (RunHeader, Vec<Episode>, VerifiedEnds) {
    static DECODED: OnceLock<(RunHeader, Vec<Episode>, VerifiedEnds)> = OnceLock::new();
    DECODED.get_or_init(|| {
        let trace = read_trace(FIXTURE).expect("the fixture reads");
        let config = world_config(&trace.header).expect("the fixture's world");
        let mut ends = VerifiedEnds::default();
        for verdict in replay_in_order(&config, &trace.episodes) {
            assert!(verdict.verified(), "the fixture replays");
            ends.record(&verdict);
        }
        (trace.header, trace.episodes, ends)
    })
}

/// Steps of the fixture's episode that are replayed (edits may repeat some, up to twice as
/// many).
const STEPS_KEPT: usize = 12;

#[derive(Arbitrary, Debug)]
enum Edit {
    /// One action value set to these bits (any float: NaN, infinities, subnormals).
    Action {
        step: u16,
        index: u8,
        bits: u32,
    },
    /// Every action of a step set to one value.
    ActionAll {
        step: u16,
        value: f32,
    },
    /// A step's action with another length.
    ActionLen {
        step: u16,
        len: u8,
    },
    /// One byte of the initial snapshot.
    SnapshotByte {
        at: u32,
        value: u8,
    },
    /// The initial snapshot cut to a length.
    SnapshotCut {
        len: u32,
    },
    /// A byte spliced into the snapshot.
    SnapshotInsert {
        at: u32,
        value: u8,
    },
    /// The episode restarts from its snapshot ("continued") or from a reset of this kind.
    ResetKind {
        continued: bool,
        kind: u8,
    },
    ResetSeed {
        seed: u64,
    },
    ContinuesEpisode {
        id: Option<u64>,
    },
    /// The k-th number of the header's world configuration (JSON) set to a value.
    ConfigNumber {
        index: u8,
        value: f64,
    },
    /// One byte of the world configuration's JSON text.
    ConfigByte {
        at: u16,
        value: u8,
    },
    /// The header's block count.
    HeaderBlocks {
        n: u32,
    },
    /// One value of the desired goal, or its length.
    Goal {
        index: u8,
        value: f32,
    },
    GoalLen {
        len: u8,
    },
    GoalKind {
        value: i32,
    },
    /// The steps cut, one repeated, two swapped, a step's index changed.
    KeepSteps {
        n: u16,
    },
    RepeatStep {
        step: u16,
    },
    SwapSteps {
        a: u16,
        b: u16,
    },
    StepIndex {
        step: u16,
        t: u32,
    },
    /// A recorded observation value or its length.
    Observation {
        step: u16,
        index: u8,
        value: f32,
    },
    ObservationLen {
        step: u16,
        len: u8,
    },
    /// The recorded world hash of a step.
    WorldHash {
        step: u16,
        value: Vec<u8>,
    },
}

#[derive(Arbitrary, Debug)]
struct Mutation {
    episode: u8,
    edits: Vec<Edit>,
}

/// Sets the `index`-th number (in document order) of a JSON value to `value`.
fn set_nth_number(v: &mut serde_json::Value, index: &mut usize, value: &serde_json::Value) -> bool {
    match v {
        serde_json::Value::Number(_) => {
            if *index == 0 {
                *v = value.clone();
                true
            } else {
                *index -= 1;
                false
            }
        }
        serde_json::Value::Array(items) => {
            items.iter_mut().any(|x| set_nth_number(x, index, value))
        }
        serde_json::Value::Object(map) => map.values_mut().any(|x| set_nth_number(x, index, value)),
        _ => false,
    }
}

fn at<T>(v: &mut [T], i: impl Into<usize>) -> Option<&mut T> {
    let n = v.len();
    if n == 0 {
        None
    } else {
        v.get_mut(i.into() % n)
    }
}

fn apply(header: &mut RunHeader, episode: &mut Episode, edit: Edit) {
    let start = &mut episode.start;
    let steps = &mut episode.steps;
    match edit {
        Edit::Action { step, index, bits } => {
            if let Some(s) = at(steps, step) {
                if let Some(a) = at(&mut s.action, index) {
                    *a = f32::from_bits(bits);
                }
            }
        }
        Edit::ActionAll { step, value } => {
            if let Some(s) = at(steps, step) {
                s.action.iter_mut().for_each(|a| *a = value);
            }
        }
        Edit::ActionLen { step, len } => {
            if let Some(s) = at(steps, step) {
                s.action.resize(len as usize % 9, 0.5);
            }
        }
        Edit::SnapshotByte { at: i, value } => {
            if let Some(b) = at(&mut start.initial_snapshot, i as usize) {
                *b = value;
            }
        }
        Edit::SnapshotCut { len } => {
            let n = start.initial_snapshot.len().max(1);
            start.initial_snapshot.truncate(len as usize % n);
        }
        Edit::SnapshotInsert { at: i, value } => {
            let n = start.initial_snapshot.len() + 1;
            start.initial_snapshot.insert(i as usize % n, value);
        }
        Edit::ResetKind { continued, kind } => {
            start.reset_kind = if continued {
                "continued".into()
            } else {
                [
                    "semantic",
                    "stacked:2",
                    "stacked:3",
                    "continuous",
                    "",
                    "stacked:99",
                ][kind as usize % 6]
                    .into()
            };
        }
        Edit::ResetSeed { seed } => start.reset_seed = seed,
        Edit::ContinuesEpisode { id } => start.continues_episode = id,
        Edit::ConfigNumber { index, value } => {
            if let Ok(mut json) =
                serde_json::from_str::<serde_json::Value>(&header.world_config_json)
            {
                if let Some(x) = serde_json::Number::from_f64(value) {
                    let mut k = index as usize;
                    set_nth_number(&mut json, &mut k, &serde_json::Value::Number(x));
                }
                header.world_config_json = json.to_string();
            }
        }
        Edit::ConfigByte { at: i, value } => {
            let mut bytes = header.world_config_json.clone().into_bytes();
            if let Some(b) = at(&mut bytes, i as usize) {
                *b = value;
            }
            header.world_config_json = String::from_utf8_lossy(&bytes).into_owned();
        }
        Edit::HeaderBlocks { n } => header.n_blocks = n,
        Edit::Goal { index, value } => {
            if let Some(g) = at(&mut start.desired_goal, index) {
                *g = value;
            }
        }
        Edit::GoalLen { len } => start.desired_goal.resize(len as usize % 64, 0.0),
        Edit::GoalKind { value } => start.goal_kind = value,
        Edit::KeepSteps { n } => steps.truncate(n as usize),
        Edit::RepeatStep { step } => {
            if let Some(s) = at(steps, step).cloned() {
                steps.insert(step as usize % steps.len(), s);
            }
        }
        Edit::SwapSteps { a, b } => {
            if !steps.is_empty() {
                let n = steps.len();
                steps.swap(a as usize % n, b as usize % n);
            }
        }
        Edit::StepIndex { step, t } => {
            if let Some(s) = at(steps, step) {
                s.t = t;
            }
        }
        Edit::Observation { step, index, value } => {
            if let Some(s) = at(steps, step) {
                if let Some(o) = at(&mut s.observation, index) {
                    *o = value;
                }
            }
        }
        Edit::ObservationLen { step, len } => {
            if let Some(s) = at(steps, step) {
                s.observation.resize(len as usize, 0.0);
            }
        }
        Edit::WorldHash { step, value } => {
            if let Some(s) = at(steps, step) {
                s.world_hash = value;
            }
        }
    }
}

fuzz_target!(|mutation: Mutation| {
    // AUTOTELIC_FUZZ_SHOW=1 prints the decoded edits (to read what an artifact does).
    if std::env::var_os("AUTOTELIC_FUZZ_SHOW").is_some() {
        eprintln!("{mutation:#?}");
    }
    let (header, episodes, ends) = fixture();
    let mut header = header.clone();
    let original = &episodes[mutation.episode as usize % episodes.len()];
    let mut episode = original.clone();
    // The first steps only: a whole episode (200 steps, each hashed) takes a quarter of a
    // second under the address sanitizer; the stages of the replay are all met in a few.
    episode.steps.truncate(STEPS_KEPT);
    for edit in mutation.edits.into_iter().take(16) {
        apply(&mut header, &mut episode, edit);
    }
    episode.steps.truncate(2 * STEPS_KEPT);
    let Ok(config) = world_config(&header) else {
        return;
    };
    let verdict = replay_episode_after(&config, &episode, ends.of_predecessor(&episode));
    let _ = (verdict.verified(), verdict.divergence);
    // Hostile actions through the physics, past the first divergence (a few steps), from the
    // episode's own reset in the (edited) configuration.
    let reset = ResetKind::parse(&original.start.reset_kind).expect("the fixture's reset kind");
    if let Ok(mut world) = World::new(&config, reset, original.start.reset_seed) {
        for step in episode.steps.iter().take(8) {
            let mut action = [0.0f32; 4];
            for (a, v) in action.iter_mut().zip(&step.action) {
                *a = *v;
            }
            world.step(action);
        }
        let _ = world.block_positions();
    }
});
