//! The random-policy baseline: the success a policy of uniform random actions reaches on a
//! run's world and evaluation classes, from seeded episodes simulated here. A learning curve
//! is read against it (a run "stuck at the random level", `analysis::health`), and
//! `autotelic bench random-policy` prints it.

use crate::sim::goals::{self, GoalError, GoalKind, GoalLayout};
use crate::sim::rng::Rng;
use crate::sim::world::{ResetKind, World, WorldConfig, WorldError};
use crate::trace::pb;
use crate::trace::rollout::{run_episode, EpisodeSpec, Outcome, Recorded};

#[derive(Debug, thiserror::Error)]
pub enum BaselineError {
    #[error("{0}")]
    World(#[from] WorldError),
    #[error("{0}")]
    Goal(#[from] GoalError),
    /// Air targets lift one block's target; the recorded configuration has more blocks.
    #[error("air_target_p {air_target_p} needs one block, the run has {n_blocks}")]
    AirTargetsNeedOneBlock { air_target_p: f64, n_blocks: usize },
}

/// One class of the baseline.
#[derive(Clone, Debug, PartialEq)]
pub struct ClassBaseline {
    pub class: String,
    /// Share of its episodes that succeed at the last step.
    pub success_rate: f64,
    /// Mean reward at the last step (blocks whose entries match, or blocks placed).
    pub mean_final_reward: f64,
    pub episodes: usize,
}

/// One uniform random action, each of the four values in [-1, 1], from `rng`: the random
/// policy of the baselines and of `autotelic demo --policy random` (stream `actions` of the
/// seed, one per episode), which therefore act alike.
pub fn random_action(rng: &mut Rng) -> [f32; 4] {
    [0; 4].map(|_: i32| rng.range_f32(-1.0, 1.0))
}

/// One episode of `steps` uniform random actions (each of the four in [-1, 1]) on `goal`, from
/// the semantic reset of stream `reset` of `seed` for `episode_id`; actions from stream
/// `actions`. Recorded as an evaluation episode of policy "random".
pub fn random_action_episode(
    config: &WorldConfig,
    seed: u64,
    episode_id: u64,
    kind: GoalKind,
    class: &str,
    goal: Vec<f32>,
    steps: u32,
) -> Result<(Recorded, Outcome), BaselineError> {
    let spec = EpisodeSpec {
        episode_id,
        phase: pb::Phase::Eval,
        goal_kind: kind,
        goal_class: class.to_string(),
        desired_goal: goal,
        reset_kind: ResetKind::Semantic,
        reset_seed: Rng::derive_seed(seed, "reset", episode_id),
        continues: None,
        policy: "random".into(),
        epoch: 0,
        steps,
    };
    let mut actions = Rng::derive(seed, "actions", episode_id);
    let mut policy = |_: &World| random_action(&mut actions);
    let mut sink = Recorded::default();
    let outcome = run_episode(config, &spec, &mut policy, &mut sink)?;
    Ok((sink, outcome))
}

/// Last-step success rate per evaluation class of a policy drawing uniform random actions, in
/// the classes' order, over `goals_per_class` goals each; with the mean reward at the last step.
///
/// `kind` picks the classes: the semantic evaluation classes (C1 ... S5), or the continuous
/// classes 0..=min(n - 1, 4) (no stack, S~2 ...) with their targets drawn around the gripper
/// start as in training's evaluation, the base drawn as `base` says (training's
/// `base_clear_of_gripper`), one-block targets raised into the air with probability
/// `air_target_p` (training's setting; 0 draws nothing). Goals, resets and actions come from
/// streams of `seed`.
pub fn random_policy_success(
    config: &WorldConfig,
    kind: GoalKind,
    goals_per_class: usize,
    seed: u64,
    steps: u32,
    base: goals::BaseDraw,
    air_target_p: f64,
) -> Result<Vec<ClassBaseline>, BaselineError> {
    let classes = baseline_goals(config, kind, goals_per_class, seed, base, air_target_p)?;
    let mut out = Vec::new();
    let mut episode_id = 0u64;
    for (class_name, class_goals) in classes {
        let mut successes = 0usize;
        let mut reward = 0.0f64;
        let episodes = class_goals.len();
        for goal in class_goals {
            let (sink, outcome) =
                random_action_episode(config, seed, episode_id, kind, &class_name, goal, steps)?;
            successes += usize::from(outcome.success_last_step);
            reward += sink
                .steps
                .last()
                .and_then(|s| s.reward)
                .map_or(0.0, f64::from);
            episode_id += 1;
        }
        let n = episodes.max(1) as f64;
        out.push(ClassBaseline {
            class: class_name,
            success_rate: successes as f64 / n,
            mean_final_reward: reward / n,
            episodes,
        });
    }
    Ok(out)
}

/// The baseline's goals, per class (its name and goals), drawn as [`random_policy_success`]
/// says.
pub fn baseline_goals(
    config: &WorldConfig,
    kind: GoalKind,
    goals_per_class: usize,
    seed: u64,
    base: goals::BaseDraw,
    air_target_p: f64,
) -> Result<Vec<(String, Vec<Vec<f32>>)>, BaselineError> {
    if air_target_p > 0.0 && !goals::air_targets_allowed(kind, config.n_blocks) {
        return Err(BaselineError::AirTargetsNeedOneBlock {
            air_target_p,
            n_blocks: config.n_blocks,
        });
    }
    let layout = GoalLayout::new(config.n_blocks)?;
    let classes = match kind {
        GoalKind::Semantic => goals::classes_for(config.n_blocks)
            .into_iter()
            .map(|class| {
                let mut rng = Rng::derive(seed, "goals", class.index() as u64);
                let g = goals::sample_class(layout, class, &mut rng, goals_per_class);
                (class.name().to_string(), g)
            })
            .collect(),
        GoalKind::Continuous => {
            let [gx, gy, _] = config.gripper_start_m;
            goals::continuous_classes_for(config.n_blocks)
                .into_iter()
                .map(|k| {
                    let mut rng = Rng::derive(seed, "goals", k as u64);
                    let mut g = goals::sample_continuous_class_with(
                        layout,
                        k,
                        [gx, gy],
                        base,
                        &mut rng,
                        goals_per_class,
                    );
                    for goal in &mut g {
                        goals::lift_air_target(goal, air_target_p, &mut rng);
                    }
                    let name = goals::continuous_class_name(k).unwrap_or("").to_string();
                    (name, g)
                })
                .collect()
        }
    };
    Ok(classes)
}

/// The mean of the classes' success rates (as a run's global success rate is).
pub fn global_success(classes: &[ClassBaseline]) -> f64 {
    classes.iter().map(|c| c.success_rate).sum::<f64>() / classes.len().max(1) as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    fn one_block() -> WorldConfig {
        WorldConfig {
            n_blocks: 1,
            ..WorldConfig::default()
        }
    }

    #[test]
    fn the_baseline_draws_the_runs_air_targets_and_refuses_them_on_more_blocks() {
        let draw = |p: f64| {
            baseline_goals(
                &one_block(),
                GoalKind::Continuous,
                40,
                7,
                goals::BaseDraw::Anywhere,
                p,
            )
            .unwrap()
        };
        let (table, air) = (draw(0.0), draw(1.0));
        assert_eq!(table.len(), 1);
        let rest = goals::TABLE_BLOCK_Z_M;
        assert!(table[0].1.iter().all(|g| (g[2] - rest).abs() < 1e-6));
        assert!(air[0]
            .1
            .iter()
            .all(|g| g[2] > rest && g[2] < rest + goals::AIR_TARGET_MAX_LIFT_M));
        // The same table draws underneath: the lift draws come after a class's goals.
        for (t, a) in table[0].1.iter().zip(&air[0].1) {
            assert_eq!(t[..2], a[..2]);
        }
        let three = WorldConfig {
            n_blocks: 3,
            ..WorldConfig::default()
        };
        let refused = random_policy_success(
            &three,
            GoalKind::Continuous,
            1,
            7,
            10,
            goals::BaseDraw::Anywhere,
            0.5,
        );
        assert!(matches!(
            refused,
            Err(BaselineError::AirTargetsNeedOneBlock { n_blocks: 3, .. })
        ));
    }
}
