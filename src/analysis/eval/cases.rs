//! Which failed episodes to show: a bounded selection made while a trace streams past.
//!
//! Per failure kind, [`CaseSelection`] keeps at most `per_kind` episodes, preferring
//! evaluation episodes, then the latest epochs, then the smallest episode ids. The choice
//! depends only on the episodes offered, never on the order they are offered in, so a report
//! shows the same cases however its replay was split over threads. Memory: `6 * per_kind`
//! episodes.

use std::cmp::Reverse;
use std::collections::BTreeMap;

use super::{EpisodeOutcome, FailureKind};
use crate::trace::{pb, Episode};

/// The ordering key of a candidate: smaller is preferred.
type Key = (u8, Reverse<u32>, u64);

/// A bounded, order-independent selection of failure cases.
#[derive(Debug)]
pub struct CaseSelection {
    per_kind: usize,
    kept: BTreeMap<FailureKind, BTreeMap<Key, Episode>>,
}

impl CaseSelection {
    /// At most `per_kind` episodes of each kind (0 keeps none).
    pub fn new(per_kind: usize) -> CaseSelection {
        CaseSelection {
            per_kind,
            kept: BTreeMap::new(),
        }
    }

    /// Offers an episode and its outcome; kept (cloned) only if it is a classified failure and
    /// among the preferred `per_kind` of its kind so far.
    pub fn offer(&mut self, outcome: &EpisodeOutcome, episode: &Episode) {
        let Some(kind) = outcome.failure else {
            return;
        };
        if self.per_kind == 0 {
            return;
        }
        let phase_rank = u8::from(episode.start.phase != pb::Phase::Eval as i32);
        let key = (
            phase_rank,
            Reverse(episode.start.epoch),
            episode.start.episode_id,
        );
        let slot = self.kept.entry(kind).or_default();
        if slot.len() >= self.per_kind {
            let worst = *slot.keys().next_back().expect("non-empty");
            if key >= worst {
                return;
            }
            slot.remove(&worst);
        }
        slot.insert(key, episode.clone());
    }

    /// The kept cases: kinds in priority order, each kind's cases preferred first.
    pub fn into_cases(self) -> Vec<(FailureKind, Episode)> {
        self.kept
            .into_iter()
            .flat_map(|(kind, eps)| eps.into_values().map(move |e| (kind, e)))
            .collect()
    }

    /// Number of cases kept.
    pub fn len(&self) -> usize {
        self.kept.values().map(|m| m.len()).sum()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analysis::replay::EpisodeVerdict;

    fn case(
        id: u64,
        epoch: u32,
        phase: pb::Phase,
        kind: Option<FailureKind>,
    ) -> (EpisodeOutcome, Episode) {
        let start = pb::EpisodeStart {
            episode_id: id,
            epoch,
            phase: phase as i32,
            ..Default::default()
        };
        let verdict = EpisodeVerdict {
            episode_id: id,
            phase: crate::trace::Phase::Unspecified,
            goal_kind: String::new(),
            goal_class: String::new(),
            policy: String::new(),
            epoch,
            steps_recorded: 0,
            steps_verified: 0,
            complete: true,
            divergence: None,
            success_last_step: kind.is_none(),
            success_ever: kind.is_none(),
            recorded_success_last_step: None,
            recorded_success_ever: None,
            final_reward: 0.0,
            final_positions: Vec::new(),
            goal_key: 0,
            verified_end: None,
        };
        let episode = Episode {
            start,
            steps: Vec::new(),
            end: None,
        };
        (
            EpisodeOutcome {
                verdict,
                failure: kind,
                unmet: None,
                handling: None,
            },
            episode,
        )
    }

    fn ids(sel: CaseSelection) -> Vec<(FailureKind, u64)> {
        sel.into_cases()
            .into_iter()
            .map(|(k, e)| (k, e.start.episode_id))
            .collect()
    }

    #[test]
    fn keeps_evaluation_then_latest_epochs_per_kind_whatever_the_order() {
        use FailureKind::*;
        let mut all = vec![
            case(0, 0, pb::Phase::Eval, Some(NeverGrasped)),
            case(1, 2, pb::Phase::Eval, Some(NeverGrasped)),
            case(2, 2, pb::Phase::Train, Some(NeverGrasped)),
            case(3, 1, pb::Phase::Eval, Some(NeverGrasped)),
            case(4, 2, pb::Phase::Eval, None),
            case(5, 2, pb::Phase::Eval, Some(NeverGrasped)),
            case(6, 0, pb::Phase::Eval, Some(Other)),
        ];
        let pick = |cases: &[(EpisodeOutcome, Episode)]| {
            let mut sel = CaseSelection::new(2);
            for (o, e) in cases {
                sel.offer(o, e);
            }
            ids(sel)
        };
        let want = vec![(NeverGrasped, 1), (NeverGrasped, 5), (Other, 6)];
        assert_eq!(pick(&all), want);
        all.reverse();
        assert_eq!(pick(&all), want, "order of offers does not matter");
        all.rotate_left(3);
        assert_eq!(pick(&all), want);
        let mut none = CaseSelection::new(0);
        none.offer(&all[0].0, &all[0].1);
        assert!(none.is_empty());
    }
}
