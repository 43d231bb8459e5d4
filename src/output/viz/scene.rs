//! What one re-simulated episode looks like, as data: the states of every step, the goal's
//! target configuration, the predicate and reward time series and the notes of a text log.
//! A pure description built from a [`Trajectory`]; [`super::rrd`] logs it to rerun.
//!
//! Steps are numbered on the `step` timeline: 0 is the state the episode starts from, `t + 1`
//! the state after the action recorded at control step `t`.

use crate::analysis::eval::failure::{self, FailureKind};
use crate::analysis::replay::{Trajectory, TrajectoryStep};
use crate::sim::demo;
use crate::sim::goals::{self, GoalKind, GoalLayout};
use crate::sim::rng::Rng;
use crate::sim::world;
use crate::trace::Episode;

/// How much a note of the text log matters (rerun's log levels).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NoteLevel {
    Info,
    Warn,
    Error,
}

/// One line of the episode's text log, at a step.
#[derive(Clone, Debug, PartialEq)]
pub struct Note {
    pub step: u32,
    pub level: NoteLevel,
    pub text: String,
}

/// A time series over the `step` timeline, one value per state.
#[derive(Clone, Debug, PartialEq)]
pub struct StepSeries {
    /// Entity path below the scene's root, e.g. `predicates/goal/above_1_0`.
    pub path: String,
    pub values: Vec<f32>,
}

/// One episode, ready to be drawn.
#[derive(Clone, Debug, PartialEq)]
pub struct Scene {
    /// Entity path of the scene's root, e.g. `failures/03_ep1234`; every entity of the scene
    /// is below it.
    pub root: String,
    /// A one-line title: trace, episode, phase, epoch, class and outcome.
    pub title: String,
    pub episode_id: u64,
    pub goal_kind: GoalKind,
    pub layout: GoalLayout,
    pub desired: Vec<f32>,
    /// Block centres (m) that satisfy the goal: the continuous goal's targets, or for a
    /// semantic goal a configuration that satisfies it (the scripted demonstrations'
    /// layout search from the start state); `None` when none was found.
    pub targets: Option<Vec<[f32; 3]>>,
    /// The states, step 0 first.
    pub states: Vec<TrajectoryStep>,
    /// Predicates (semantic) or per-block distances to the target (continuous), the reward
    /// and the number of unmet goal entries, one value per state.
    pub series: Vec<StepSeries>,
    pub notes: Vec<Note>,
}

/// Why a scene could not be built.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SceneError {
    #[error("episode {episode_id}: its start did not replay, so there is nothing to draw")]
    NoStart { episode_id: u64 },
    #[error("episode {episode_id}: {reason}")]
    Layout { episode_id: u64, reason: String },
}

/// Name of a semantic goal entry: `close_0_1` (blocks 0 and 1 close) or `above_2_0` (block 2
/// directly above block 0).
pub fn entry_name(layout: GoalLayout, index: usize) -> String {
    let (predicate, a, b) = entry_pair(layout, index);
    format!("{predicate}_{a}_{b}")
}

/// The predicate of semantic goal entry `index` and the two blocks it relates: `("close", a,
/// b)` or `("above", a, b)` (block `a` directly above block `b`).
pub fn entry_pair(layout: GoalLayout, index: usize) -> (&'static str, usize, usize) {
    if index < layout.n_close() {
        let (a, b) = layout.close_pair(index);
        ("close", a, b)
    } else {
        let (a, b) = layout.above_pair(index);
        ("above", a, b)
    }
}

/// The goal in words: the true predicates of a semantic goal (`above(2,0) close(0,1) ...`), or
/// a continuous goal's target per block (cm).
pub fn describe_goal(layout: GoalLayout, kind: GoalKind, desired: &[f32]) -> String {
    match kind {
        GoalKind::Semantic => {
            let words: Vec<String> = (0..layout.semantic_len())
                .filter(|&i| desired.get(i).is_some_and(|&v| v > 0.0))
                .map(|i| {
                    let (predicate, a, b) = entry_pair(layout, i);
                    format!("{predicate}({a},{b})")
                })
                .collect();
            if words.is_empty() {
                "no predicate true (every block apart)".into()
            } else {
                words.join(" ")
            }
        }
        GoalKind::Continuous => (0..layout.n_blocks)
            .map(|i| {
                let [x, y, z] = layout.continuous_entries(i);
                format!(
                    "block {i} -> ({:.1}, {:.1}, {:.1}) cm",
                    100.0 * desired.get(x).copied().unwrap_or(f32::NAN),
                    100.0 * desired.get(y).copied().unwrap_or(f32::NAN),
                    100.0 * desired.get(z).copied().unwrap_or(f32::NAN)
                )
            })
            .collect::<Vec<_>>()
            .join(", "),
    }
}

/// Builds the scene of `episode` from its re-simulated `trajectory` (kept by
/// [`crate::analysis::replay::replay_episode_with`]). `root` is the entity path to put it under, `trace`
/// the trace's name for the title, `failure` the episode's failure kind if it failed.
pub fn build(
    root: &str,
    trace: &str,
    episode: &Episode,
    trajectory: &Trajectory,
    failure: Option<FailureKind>,
) -> Result<Scene, SceneError> {
    let start = &episode.start;
    let episode_id = start.episode_id;
    let n_blocks = trajectory
        .start
        .as_ref()
        .map(|s| s.blocks.len())
        .ok_or(SceneError::NoStart { episode_id })?;
    let layout = GoalLayout::new(n_blocks).map_err(|e| SceneError::Layout {
        episode_id,
        reason: e.to_string(),
    })?;
    let kind = trajectory.goal_kind;
    let desired = start.desired_goal.clone();
    let mut states = Vec::with_capacity(trajectory.steps.len() + 1);
    states.extend(trajectory.start.iter().cloned());
    states.extend(trajectory.steps.iter().cloned());
    let targets = match kind {
        GoalKind::Continuous => Some(
            (0..n_blocks)
                .map(|i| {
                    let [x, y, z] = layout.continuous_entries(i);
                    [desired[x], desired[y], desired[z]]
                })
                .collect(),
        ),
        GoalKind::Semantic => {
            // Seeded from the episode, so the same episode always shows the same targets.
            let mut rng = Rng::derive(start.reset_seed, "scene-targets", episode_id);
            demo::target_configuration(layout, &desired, &states[0].blocks, &mut rng).ok()
        }
    };
    let success_last = states
        .last()
        .is_some_and(|s| goals::success(kind, layout, &s.achieved, &desired));
    let outcome = match failure {
        Some(k) => format!("failed: {}", k.name()),
        None if success_last => "succeeded".into(),
        None => "failed".into(),
    };
    let title = format!(
        "{trace} episode {episode_id} ({}, epoch {}, {}): {outcome}",
        crate::trace::Phase::of(start.phase).name(),
        start.epoch,
        start.goal_class
    );
    let series = step_series(layout, kind, &desired, &states);
    let notes = notes(layout, kind, &desired, &states, failure, &title);
    Ok(Scene {
        root: root.to_string(),
        title,
        episode_id,
        goal_kind: kind,
        layout,
        desired,
        targets,
        states,
        series,
        notes,
    })
}

/// The time series of a scene: `reward`, `unmet_entries`, and per predicate (semantic:
/// `predicates/goal/<entry>` for the entries the goal wants true, `predicates/other/<entry>`
/// for the rest) or per block (continuous: `distance_to_target/block_<i>`, m).
fn step_series(
    layout: GoalLayout,
    kind: GoalKind,
    desired: &[f32],
    states: &[TrajectoryStep],
) -> Vec<StepSeries> {
    let mut out = vec![
        StepSeries {
            path: "reward".into(),
            values: states.iter().map(|s| s.reward).collect(),
        },
        StepSeries {
            path: "unmet_entries".into(),
            values: states
                .iter()
                .map(|s| failure::unmet_entries(layout, kind, &s.achieved, desired) as f32)
                .collect(),
        },
    ];
    match kind {
        GoalKind::Semantic => {
            for i in 0..layout.semantic_len() {
                let group = if desired[i] > 0.0 { "goal" } else { "other" };
                out.push(StepSeries {
                    path: format!("predicates/{group}/{}", entry_name(layout, i)),
                    values: states
                        .iter()
                        .map(|s| if s.achieved[i] > 0.0 { 1.0 } else { 0.0 })
                        .collect(),
                });
            }
        }
        GoalKind::Continuous => {
            for b in 0..layout.n_blocks {
                let [x, y, z] = layout.continuous_entries(b);
                out.push(StepSeries {
                    path: format!("distance_to_target/block_{b}"),
                    values: states
                        .iter()
                        .map(|s| {
                            let p = s.blocks[b];
                            ((p[0] - desired[x]).powi(2)
                                + (p[1] - desired[y]).powi(2)
                                + (p[2] - desired[z]).powi(2))
                            .sqrt()
                        })
                        .collect(),
                });
            }
        }
    }
    out
}

/// The text log: the episode and its goal at step 0; every grasp and release, block fallen off
/// the table, goal reached and lost, as they happen; the classification (with its rule) at the
/// last step.
fn notes(
    layout: GoalLayout,
    kind: GoalKind,
    desired: &[f32],
    states: &[TrajectoryStep],
    failure: Option<FailureKind>,
    title: &str,
) -> Vec<Note> {
    let mut notes = vec![
        Note {
            step: 0,
            level: NoteLevel::Info,
            text: title.to_string(),
        },
        Note {
            step: 0,
            level: NoteLevel::Info,
            text: format!("goal: {}", describe_goal(layout, kind, desired)),
        },
    ];
    let mut held: Option<usize> = None;
    let mut fallen = vec![false; layout.n_blocks];
    let mut reached = false;
    for (t, s) in states.iter().enumerate() {
        let t = t as u32;
        let now = failure::grasped_block(s);
        if now != held {
            if let Some(b) = held {
                notes.push(Note {
                    step: t,
                    level: NoteLevel::Info,
                    text: format!("released block {b}"),
                });
            }
            if let Some(b) = now {
                let riders = failure::stack_on(&s.blocks, b);
                let text = if riders.len() > 1 {
                    format!("grasped block {b}, carrying {:?} on it", &riders[1..])
                } else {
                    format!("grasped block {b}")
                };
                notes.push(Note {
                    step: t,
                    level: NoteLevel::Info,
                    text,
                });
            }
            held = now;
        }
        for (b, gone) in fallen.iter_mut().enumerate() {
            if !*gone && world::is_fallen(s.blocks[b]) {
                *gone = true;
                notes.push(Note {
                    step: t,
                    level: NoteLevel::Warn,
                    text: format!("block {b} fell off the table"),
                });
            }
        }
        let ok = goals::success(kind, layout, &s.achieved, desired);
        if ok != reached {
            notes.push(Note {
                step: t,
                level: if ok { NoteLevel::Info } else { NoteLevel::Warn },
                text: if ok {
                    "goal reached".into()
                } else {
                    "goal lost".into()
                },
            });
            reached = ok;
        }
    }
    let last = states.len().saturating_sub(1) as u32;
    match failure {
        Some(k) => notes.push(Note {
            step: last,
            level: NoteLevel::Error,
            text: format!("{}: {}", k.name(), k.rule()),
        }),
        None => notes.push(Note {
            step: last,
            level: NoteLevel::Info,
            text: if reached {
                "success at the last step".into()
            } else {
                "no success at the last step".into()
            },
        }),
    }
    notes
}

/// Makes `s` safe as one entity-path part: letters, digits, `-` and `_` kept, anything else
/// `_`.
pub fn path_part(s: &str) -> String {
    s.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}
