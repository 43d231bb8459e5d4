//! The learning-progress curriculum of continuous goals (docs/curriculum.md).
//!
//! Self-evaluation outcomes (last-step successes with the deterministic policy) are queued per
//! class, the last `window` of them. A class with more than `min_outcomes` outcomes has a
//! competence (mean of the newer half) and a learning progress
//! `|sum(newer half) - sum(older half)| / length`; others have both at 0. Training classes are
//! drawn in proportion to learning progress (uniformly while all of it is 0), replay batches
//! with `epsilon / n + (1 - epsilon) * p`.

use std::collections::VecDeque;

use crate::sim::rng::Rng;

/// Outcomes kept per class (the original code declared this window but never enforced it).
pub const WINDOW: usize = 1000;
/// Outcomes a class needs before its competence and progress count, in the paper's runs of
/// [`PAPER_WORKERS`] workers.
pub const MIN_OUTCOMES: usize = 42;
/// Workers of the paper's runs.
pub const PAPER_WORKERS: usize = 24;
/// The least minimum the worker-count rule gives ([`min_outcomes_for_workers`]).
pub const MIN_OUTCOMES_FLOOR: usize = 10;

/// The minimum outcome count for a run of `workers` workers in all: the paper's 42 scaled by
/// `workers / 24` (rounded up), at least [`MIN_OUTCOMES_FLOOR`]. A class gathers outcomes in
/// proportion to the workers, so the curriculum moves after about as many epochs as the
/// paper's did (about one): with one worker, 10 outcomes instead of 42, reached in about 2
/// epochs per 2 classes instead of about 20 (docs/curriculum.md#minimum-count).
pub fn min_outcomes_for_workers(workers: usize) -> usize {
    (MIN_OUTCOMES * workers)
        .div_ceil(PAPER_WORKERS)
        .max(MIN_OUTCOMES_FLOOR)
}
/// Share of the replay class distribution that is uniform.
pub const REPLAY_EPSILON: f64 = 0.1;

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Curriculum {
    queues: Vec<VecDeque<bool>>,
    window: usize,
    min_outcomes: usize,
    /// The class probabilities as last recomputed ([`Curriculum::refresh`]), when they are
    /// recomputed once per epoch (the original's); `None`: recomputed from the queues at every
    /// draw.
    #[serde(default)]
    frozen: Option<Vec<f64>>,
}

impl Curriculum {
    pub fn new(n_classes: usize) -> Curriculum {
        Curriculum::with_window(n_classes, WINDOW, MIN_OUTCOMES)
    }

    pub fn with_window(n_classes: usize, window: usize, min_outcomes: usize) -> Curriculum {
        Curriculum {
            queues: vec![VecDeque::new(); n_classes],
            window: window.max(2),
            min_outcomes,
            frozen: None,
        }
    }

    /// Probabilities recomputed only by [`Curriculum::refresh`] (once per epoch, as the
    /// original), uniform until the first.
    pub fn per_epoch(mut self) -> Curriculum {
        let n = self.n_classes();
        self.frozen = Some(vec![1.0 / n as f64; n]);
        self
    }

    /// Recomputes the per-epoch probabilities from the queues (nothing when they are live).
    pub fn refresh(&mut self) {
        if self.frozen.is_some() {
            self.frozen = Some(self.live_probabilities());
        }
    }

    pub fn min_outcomes(&self) -> usize {
        self.min_outcomes
    }

    pub fn n_classes(&self) -> usize {
        self.queues.len()
    }

    /// Records a self-evaluation outcome of `class`.
    pub fn record(&mut self, class: usize, success: bool) {
        let q = &mut self.queues[class];
        q.push_back(success);
        // The window is enforced: the oldest outcome leaves.
        while q.len() > self.window {
            q.pop_front();
        }
    }

    pub fn outcomes(&self, class: usize) -> usize {
        self.queues[class].len()
    }

    fn halves(&self, class: usize) -> Option<(f64, f64, usize)> {
        let q = &self.queues[class];
        if q.len() <= self.min_outcomes {
            return None;
        }
        let n = q.len();
        let older: usize = q.iter().take(n / 2).filter(|&&s| s).count();
        let newer: usize = q.iter().skip(n / 2).filter(|&&s| s).count();
        Some((older as f64, newer as f64, n))
    }

    /// Mean success of the newer half of the class's queue (0 before `min_outcomes`).
    pub fn competence(&self, class: usize) -> f64 {
        match self.halves(class) {
            Some((_, newer, n)) => newer / (n - n / 2) as f64,
            None => 0.0,
        }
    }

    /// `|sum(newer) - sum(older)| / length` (0 before `min_outcomes`).
    pub fn learning_progress(&self, class: usize) -> f64 {
        match self.halves(class) {
            Some((older, newer, n)) => (newer - older).abs() / n as f64,
            None => 0.0,
        }
    }

    /// Probabilities of drawing each class for training: as of the last
    /// [`Curriculum::refresh`] when per epoch, else from the queues now.
    pub fn probabilities(&self) -> Vec<f64> {
        match &self.frozen {
            Some(p) => p.clone(),
            None => self.live_probabilities(),
        }
    }

    /// `LP / sum(LP)` from the queues now (uniform when every LP is 0).
    fn live_probabilities(&self) -> Vec<f64> {
        let lp: Vec<f64> = (0..self.n_classes())
            .map(|c| self.learning_progress(c))
            .collect();
        let total: f64 = lp.iter().sum();
        if total > 0.0 {
            lp.iter().map(|l| l / total).collect()
        } else {
            vec![1.0 / self.n_classes() as f64; self.n_classes()]
        }
    }

    /// Probabilities of drawing each class for a replay batch.
    pub fn replay_probabilities(&self) -> Vec<f64> {
        let n = self.n_classes() as f64;
        self.probabilities()
            .iter()
            .map(|p| REPLAY_EPSILON / n + (1.0 - REPLAY_EPSILON) * p)
            .collect()
    }

    /// A class drawn from `probabilities`.
    pub fn sample_class(&self, rng: &mut Rng) -> usize {
        sample_categorical(&self.probabilities(), rng)
    }
}

/// Index drawn with the given probabilities (which sum to about 1).
pub fn sample_categorical(p: &[f64], rng: &mut Rng) -> usize {
    let u = rng.uniform_f64() * p.iter().sum::<f64>();
    let mut acc = 0.0;
    for (i, &pi) in p.iter().enumerate() {
        acc += pi;
        if u < acc {
            return i;
        }
    }
    p.len() - 1
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nothing_counts_before_the_minimum() {
        let mut c = Curriculum::new(5);
        for _ in 0..MIN_OUTCOMES {
            c.record(0, true);
        }
        assert_eq!(c.learning_progress(0), 0.0);
        assert_eq!(c.competence(0), 0.0);
        assert_eq!(c.probabilities(), vec![0.2; 5]);
    }

    #[test]
    fn progress_and_competence_from_the_halves() {
        let mut c = Curriculum::new(2);
        // 50 failures then 50 successes: LP = |50 - 0| / 100, competence of the newer half 1.
        for i in 0..100 {
            c.record(1, i >= 50);
        }
        assert!((c.learning_progress(1) - 0.5).abs() < 1e-12);
        assert!((c.competence(1) - 1.0).abs() < 1e-12);
        assert_eq!(c.probabilities(), vec![0.0, 1.0]);
        let r = c.replay_probabilities();
        assert!((r[0] - 0.05).abs() < 1e-12 && (r[1] - 0.95).abs() < 1e-12);
    }

    #[test]
    fn per_epoch_probabilities_change_only_on_refresh() {
        let mut c = Curriculum::new(2).per_epoch();
        for i in 0..100 {
            c.record(1, i >= 50);
        }
        assert_eq!(c.probabilities(), vec![0.5, 0.5], "until the epoch ends");
        c.refresh();
        assert_eq!(c.probabilities(), vec![0.0, 1.0]);
        for _ in 0..100 {
            c.record(0, false);
        }
        c.record(1, true);
        assert_eq!(
            c.probabilities(),
            vec![0.0, 1.0],
            "until the next epoch ends"
        );
    }

    #[test]
    fn the_minimum_scales_with_the_workers() {
        assert_eq!(min_outcomes_for_workers(24), MIN_OUTCOMES, "the paper's");
        assert_eq!(min_outcomes_for_workers(48), 84);
        assert_eq!(min_outcomes_for_workers(1), MIN_OUTCOMES_FLOOR);
        assert_eq!(min_outcomes_for_workers(2), MIN_OUTCOMES_FLOOR);
        assert_eq!(min_outcomes_for_workers(12), 21);
    }

    #[test]
    fn the_window_is_enforced() {
        let mut c = Curriculum::new(1);
        for i in 0..3000 {
            c.record(0, i % 3 == 0);
        }
        assert_eq!(c.outcomes(0), WINDOW);
    }

    #[test]
    fn sampling_follows_the_probabilities() {
        let mut rng = Rng::new(4);
        let p = [0.1, 0.0, 0.9];
        let mut counts = [0usize; 3];
        for _ in 0..10_000 {
            counts[sample_categorical(&p, &mut rng)] += 1;
        }
        assert_eq!(counts[1], 0);
        assert!((counts[2] as f64 / 10_000.0 - 0.9).abs() < 0.02);
    }
}
