//! Goal discovery (docs/learning.md#semantic-goal-discovery): the goals an agent may pursue are
//! the final configurations of its episodes so far, drawn uniformly; before anything is
//! discovered, a random +-1 vector. Held-out configurations of a transfer scenario never enter
//! (docs/goals.md#holding-goals-out): an episode reaching a held-out configuration at
//! any step is not stored, does not update the normalisers and adds nothing here.

use std::collections::BTreeSet;

use crate::sim::goals::{self, GoalLayout, TransferScenario};
use crate::sim::rng::Rng;

/// Discovered configurations, in discovery order (sampling is uniform over them).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DiscoveredGoals {
    goals: Vec<Vec<f32>>,
    /// Sign bits of each discovered goal, for de-duplication (ordered: no hash iteration).
    seen: BTreeSet<Vec<bool>>,
}

fn key(goal: &[f32]) -> Vec<bool> {
    goal.iter().map(|&v| v > 0.0).collect()
}

impl DiscoveredGoals {
    pub fn new() -> DiscoveredGoals {
        DiscoveredGoals::default()
    }

    pub fn len(&self) -> usize {
        self.goals.len()
    }

    pub fn is_empty(&self) -> bool {
        self.goals.is_empty()
    }

    /// Adds a final configuration; returns whether it was new.
    pub fn add(&mut self, config: &[f32]) -> bool {
        if self.seen.insert(key(config)) {
            self.goals.push(config.to_vec());
            true
        } else {
            false
        }
    }

    pub fn contains(&self, config: &[f32]) -> bool {
        self.seen.contains(&key(config))
    }

    /// A goal to pursue: uniform over the discovered ones, a random vector before any.
    pub fn sample(&self, layout: GoalLayout, rng: &mut Rng) -> Vec<f32> {
        if self.goals.is_empty() {
            goals::random_semantic_goal(layout, rng)
        } else {
            self.goals[rng.index(self.goals.len())].clone()
        }
    }

    pub fn goals(&self) -> &[Vec<f32>] {
        &self.goals
    }
}

/// Whether any achieved configuration of an episode (initial one included) is held out.
pub fn touches_held_out<'a>(
    scenario: TransferScenario,
    layout: GoalLayout,
    achieved: impl IntoIterator<Item = &'a [f32]>,
) -> bool {
    scenario != TransferScenario::None
        && achieved
            .into_iter()
            .any(|ag| goals::is_held_out(scenario, layout, ag))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::goals::{sample_class, SemanticClass};

    #[test]
    fn discovery_deduplicates_and_samples_what_it_has() {
        let layout = GoalLayout::new(5).unwrap();
        let mut d = DiscoveredGoals::new();
        let mut rng = Rng::new(1);
        let random = d.sample(layout, &mut rng);
        assert_eq!(random.len(), 30);
        let g = sample_class(layout, SemanticClass::S2, &mut rng, 2);
        assert!(d.add(&g[0]));
        assert!(!d.add(&g[0]));
        assert!(d.add(&g[1]));
        assert_eq!(d.len(), 2);
        for _ in 0..20 {
            let s = d.sample(layout, &mut rng);
            assert!(s == g[0] || s == g[1]);
        }
    }

    #[test]
    fn an_episode_touching_a_held_out_goal_at_its_last_step_is_caught() {
        // The original code only checked the steps before the last one.
        let layout = GoalLayout::new(5).unwrap();
        let mut rng = Rng::new(2);
        let safe = sample_class(layout, SemanticClass::S2, &mut rng, 1).remove(0);
        let held = sample_class(layout, SemanticClass::S2S2, &mut rng, 1).remove(0);
        let mut steps: Vec<&[f32]> = vec![&safe; 10];
        assert!(!touches_held_out(
            TransferScenario::Combinations,
            layout,
            steps.iter().copied()
        ));
        steps.push(&held);
        assert!(touches_held_out(
            TransferScenario::Combinations,
            layout,
            steps.iter().copied()
        ));
        assert!(!touches_held_out(
            TransferScenario::None,
            layout,
            steps.iter().copied()
        ));
    }
}
