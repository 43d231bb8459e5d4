//! Every hyperparameter of a training run, one documented field each, read from TOML. The
//! defaults are the paper's schedule (docs/learning.md#schedule) for one worker; the presets
//! in `configs/` name the paper's agents. Configurations written before `stacked_mlp`,
//! `flat_hidden_layers` and `in_wiring` existed are read as they were meant
//! ([`TrainConfig::from_toml`]).

use serde::{Deserialize, Serialize};

use crate::learn::agent::{Arch, Dims, EdgeFeatures, InWiring, Pooling, SacConfig};
use crate::learn::nn::AdamConfig;
use crate::sim::goals::{air_targets_allowed, GoalKind, TransferScenario};
use crate::sim::world::HandCommand;

/// How the episodes of one training cycle start (docs/learning.md#training-cycle).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CycleReset {
    /// The paper's: a worker resets once per cycle and draws one goal; each further episode
    /// continues from where the previous one ended, with the same goal, unless a block fell
    /// below the table top (or, for continuous goals, the previous episode succeeded): then
    /// it starts from a fresh reset of the same kind.
    Continue,
    /// Every training episode gets its own goal and a fresh reset.
    Fresh,
}

crate::named_enum!(CycleReset, "cycle reset", {
    Continue => "continue",
    Fresh => "fresh",
});

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// Actor-critic architecture: "flat", "rn", "gn", "in" or "ds".
    pub arch: Arch,
    /// Goal space: "semantic" (close / above predicates, goal discovery) or "continuous"
    /// (target coordinates, the learning-progress curriculum).
    pub goal_kind: GoalKind,
    /// What the edge network sees of its two blocks: "positions" (3 values each, the public
    /// refactor and the PyTorch peer) or "all" (the 15 features, the paper's semantic runs).
    pub edge_features: EdgeFeatures,
    /// NN_node output width as a multiple of its input, 2 or 3 (GN, IN, DS; the paper's
    /// semantic runs used 3).
    pub node_factor: usize,
    /// Pooling of every set: "attention" (the paper's) or "sum" (the ablation).
    pub pooling: Pooling,
    /// RN's NN_edge and DS's NN_node each followed by a second, stacked MLP of the same output
    /// width: true is the paper's RN and DS (the authors' experiment branches, the "matched
    /// capacity" of docs/learning.md#matched-capacity), false one MLP (the later refactor, the
    /// PyTorch peer). GN, IN and Flat have none. The key `matched` of older configurations
    /// reads as this one. `autotelic nets` lists the parameter counts.
    #[serde(alias = "matched")]
    pub stacked_mlp: bool,
    /// Flat's hidden layers, 2 or 3: 2 is the paper's (every branch of the authors' code); 3
    /// is the deeper Flat the paper's text speaks of, which no branch has (an ablation).
    pub flat_hidden_layers: usize,
    /// IN's wiring (docs/learning.md#in): "shared" is the paper's (the authors' code): the
    /// actor has no edge stage of its own but reads the critic's NN_edge and edge attention,
    /// which only the critic's loss trains; the target critic reads the online edge stage;
    /// continuous edges carry both blocks' target-minus-achieved coordinates (6 values).
    /// "separate": an edge stage of the actor's own, the target's own copy, block i's 3
    /// coordinates on continuous edges.
    pub in_wiring: InWiring,
    /// Worker threads, each with its own world, replay buffer and random streams; their
    /// gradients are summed before each Adam step (paper: 24 MPI processes). A seed gives one
    /// run for a given number of workers.
    pub workers: usize,
    /// Blocks in the world, 1..=6 (one block, a push task: continuous goals and the flat
    /// network only).
    pub n_blocks: usize,
    /// Transfer scenario whose held-out goals are never trained on: "none", "combinations"
    /// (scenario 1) or "pyramids-and-stacks" (scenarios 2 and 3).
    pub scenario: TransferScenario,
    /// Epochs to run.
    pub epochs: u32,
    /// Cycles per epoch (paper: 50).
    pub cycles_per_epoch: u32,
    /// Training episodes per cycle and worker (paper: 2): one goal for all of them with
    /// `cycle_reset = "continue"`, a goal each with "fresh".
    pub episodes_per_cycle: u32,
    /// Gradient updates per cycle (paper: 30).
    pub updates_per_cycle: u32,
    /// Transitions per update (paper: 256).
    pub batch_size: usize,
    /// Replay capacity per worker, in whole episodes (paper: 5000 = 1e6 transitions; at
    /// most 1e7).
    pub buffer_episodes: usize,
    /// Control steps per episode (paper: 200).
    pub episode_steps: u32,
    /// Discount (the original code's 0.98; the paper's table says 0.99).
    pub gamma: f64,
    /// Entropy weight, 0 or more; the initial one, above 0, when `tune_alpha`.
    pub alpha: f64,
    /// Tune the entropy weight towards the target entropy -4 (off in the paper).
    pub tune_alpha: bool,
    /// Adam learning rate of actor and critics.
    pub lr: f64,
    /// Polyak factor of the target critics: target <- polyak target + (1 - polyak) online
    /// (in [0, 1]).
    pub polyak: f64,
    /// Target critics are averaged every this many updates (1..=1e9).
    pub target_update_every: u64,
    /// MC-HER: probability of relabelling each block of a sampled transition (k = 4: 0.8).
    pub her_future_p: f64,
    /// Evaluate every this many epochs (0: never).
    pub eval_every_epochs: u32,
    /// Evaluation goals per class (paper: 24; at most 1e5).
    pub eval_goals_per_class: usize,
    /// Write about one training episode in this many to the trace in full (0: none): every
    /// this many-th episode, or with `cycle_reset = "continue"` every this many-th worker
    /// cycle whole, so its continued episodes replay. Evaluation episodes are always written.
    pub trace_train_every: u32,
    /// Continuous goals: draw training classes by learning progress (docs/curriculum.md);
    /// false draws them uniformly (the ablation).
    pub curriculum: bool,
    /// Continuous goals: probability that a cycle is a self-evaluation feeding the curriculum.
    pub self_eval_p: f64,
    /// Continuous goals: probability that a training episode starts from an exact stack of
    /// 2..5 blocks (the biased reset; 0 is the ablation).
    pub biased_reset_p: f64,
    /// Semantic goals: probability that a training cycle starts from a stack of 2 blocks (the
    /// others on the table) instead of the unbiased reset. Not the paper's: its semantic runs
    /// never bias their resets (0, the default). The authors' earlier semantic agent (DECSTR)
    /// starts 30% of its episodes stacked, most of them 2 high: with no stack in an episode,
    /// hindsight relabelling makes no stack goal of it. Evaluation resets stay unbiased. Not
    /// written into a run's recorded configuration while 0, so runs without it keep their bytes.
    #[serde(skip_serializing_if = "is_zero")]
    pub semantic_stacked_reset_p: f64,
    /// Continuous goals on one block: probability that a goal's target is raised into the air
    /// by up to 0.2 m (`goals::AIR_TARGET_MAX_LIFT_M`), training, self-evaluation and
    /// evaluation goals alike: FetchPickAndPlace's task, a rung of the learning ladder that
    /// asks whether a block can be grasped and carried (FetchPickAndPlace: 0.5). Not the
    /// paper's (0, the default); the goal class stays "no stack". Not written into a run's
    /// recorded configuration while 0, so runs without it keep their bytes.
    #[serde(skip_serializing_if = "is_zero")]
    pub air_target_p: f64,
    /// Write a checkpoint every this many epochs (0: only at the end).
    pub checkpoint_every_epochs: u32,
    /// Probability that a training step takes a uniform random action in [-1, 1]^4 instead of
    /// the policy's sample (the original HER code's `random_eps`, 0.3 there; not in the paper's
    /// SAC, so 0 by default). Evaluation and self-evaluation never do.
    pub random_action_p: f64,
    /// Keep the fingers shut in every episode (the finger command is replaced by "close"), as
    /// Fetch's Push task blocks its gripper: a diagnostic setting for pushing-only problems;
    /// off in the paper.
    pub fingers_closed: bool,
    /// World setting: how an action moves the hand, "relative" (to where the hand is, as
    /// Fetch: the paper's) or "accumulated" (to the previous target).
    pub hand_command: HandCommand,
    /// How a cycle's training episodes start: "continue" (the paper's: one reset and one goal
    /// per worker and cycle, later episodes continue from the previous one's end) or "fresh"
    /// (every episode its own goal and reset). Evaluation and self-evaluation episodes always
    /// start from a fresh unbiased reset.
    pub cycle_reset: CycleReset,
    /// Continuous goals: store self-evaluation episodes in the replay buffer, feed them to the
    /// normalisers and train on them, as the original (held-out goals are still filtered).
    pub self_eval_trained: bool,
    /// Continuous goals: the goal normaliser is fed the desired goals of each stored episode's
    /// transitions relabelled as MC-HER would (the original), instead of its achieved goals.
    pub goal_norm_relabelled: bool,
    /// Continuous goals: recompute the learning progress and the class probabilities once per
    /// epoch (the original), instead of at every draw.
    pub lp_per_epoch: bool,
    /// Continuous goals: a replay batch draws its class from the full replay probabilities
    /// and, when the buffer holds no episode of it, an episode uniformly (the original);
    /// false draws among the classes held, renormalised.
    pub replay_absent_class_uniform: bool,
    /// Continuous goals: self-evaluation outcomes a class needs before its learning progress
    /// counts; 0: the paper's 42 scaled with the number of workers, at least 10
    /// (`curriculum::min_outcomes_for_workers`; 10 for one or two workers).
    pub curriculum_min_outcomes: usize,
    /// Continuous goals with more than 4 blocks: block 0's target is redrawn while within
    /// 0.09 m (xy) of the gripper start, in every goal of the run, and a training episode's
    /// table reset keeps block 0 as clear (the original's, whose training reset is a no-stack
    /// goal draw); false draws the base anywhere. No effect with 4 blocks or fewer.
    pub base_clear_of_gripper: bool,
    /// A name for this run's condition, shown after the agent's in comparisons ("S-RN
    /// paper"): runs of one architecture that differ in other settings are told apart by it.
    /// Empty: the agent's name alone.
    pub label: String,
}

fn is_zero(p: &f64) -> bool {
    *p == 0.0
}

/// Settings added after the first recorded runs, with the value that reproduces a run made
/// before each existed: a checkpoint's configuration that lacks one gets this value, never
/// today's default.
fn settings_added() -> Vec<(&'static str, toml::Value)> {
    use toml::Value::{Boolean, Integer, String as Text};
    vec![
        ("hand_command", Text("accumulated".into())),
        ("cycle_reset", Text("fresh".into())),
        ("self_eval_trained", Boolean(false)),
        ("goal_norm_relabelled", Boolean(false)),
        ("lp_per_epoch", Boolean(false)),
        ("replay_absent_class_uniform", Boolean(false)),
        ("curriculum_min_outcomes", Integer(42)),
        ("base_clear_of_gripper", Boolean(false)),
    ]
}

impl Default for TrainConfig {
    /// The paper's schedule for one worker; the learner's settings are SAC's own defaults
    /// ([`SacConfig::default`]), written once there.
    fn default() -> Self {
        let sac = SacConfig::default();
        TrainConfig {
            arch: Arch::Rn,
            goal_kind: GoalKind::Semantic,
            edge_features: EdgeFeatures::Positions,
            node_factor: 2,
            pooling: Pooling::Attention,
            stacked_mlp: true,
            flat_hidden_layers: 2,
            in_wiring: InWiring::Shared,
            workers: 1,
            n_blocks: 5,
            scenario: TransferScenario::None,
            epochs: 150,
            cycles_per_epoch: 50,
            episodes_per_cycle: 2,
            updates_per_cycle: 30,
            batch_size: 256,
            buffer_episodes: 5000,
            episode_steps: 200,
            gamma: sac.gamma,
            alpha: sac.alpha,
            tune_alpha: sac.tune_alpha,
            lr: sac.adam.lr,
            polyak: sac.polyak,
            target_update_every: sac.target_every,
            her_future_p: 0.8,
            eval_every_epochs: 1,
            eval_goals_per_class: 24,
            trace_train_every: 50,
            curriculum: true,
            self_eval_p: 0.1,
            biased_reset_p: 0.2,
            semantic_stacked_reset_p: 0.0,
            air_target_p: 0.0,
            checkpoint_every_epochs: 1,
            random_action_p: 0.0,
            fingers_closed: false,
            hand_command: HandCommand::RelativeToHand,
            cycle_reset: CycleReset::Continue,
            self_eval_trained: true,
            goal_norm_relabelled: true,
            lp_per_epoch: true,
            replay_absent_class_uniform: true,
            curriculum_min_outcomes: 0,
            base_clear_of_gripper: true,
            label: String::new(),
        }
    }
}

impl TrainConfig {
    /// The sizes and settings of this run's networks.
    pub fn dims(&self) -> Dims {
        Dims {
            goal_kind: self.goal_kind,
            edge_features: self.edge_features,
            node_factor: self.node_factor,
            stacked_mlp: self.stacked_mlp,
            flat_hidden_layers: self.flat_hidden_layers,
            in_wiring: self.in_wiring,
            ..Dims::semantic(self.n_blocks)
        }
    }

    /// The learner's settings of this run.
    pub fn sac_config(&self) -> SacConfig {
        SacConfig {
            gamma: self.gamma,
            alpha: self.alpha,
            tune_alpha: self.tune_alpha,
            polyak: self.polyak,
            target_every: self.target_update_every,
            adam: AdamConfig {
                lr: self.lr,
                ..AdamConfig::default()
            },
            ..SacConfig::default()
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("{path}: {reason}")]
    Parse { path: String, reason: String },
    #[error("{path}: {field} = {value}: {reason}")]
    Invalid {
        path: String,
        field: &'static str,
        value: String,
        reason: String,
    },
}

impl TrainConfig {
    /// Parses TOML text; `path` only names the source in errors. A configuration that names
    /// `matched` was written before `stacked_mlp`, `flat_hidden_layers` and `in_wiring`
    /// existed (a checkpoint's, a run directory's): `matched` then also gave Flat its third
    /// hidden layer and IN had the separate wiring, which is how the settings it does not name
    /// are read, so that it builds the networks it was written with; the settings added since
    /// (`settings_added`) likewise read with the values it ran with, as a checkpoint's do
    /// ([`TrainConfig::from_recorded_toml`]), so an old run's file reruns that run.
    pub fn from_toml(text: &str, path: &str) -> Result<TrainConfig, ConfigError> {
        if let Ok(table) = toml::from_str::<toml::Table>(text) {
            let old = table.contains_key("matched");
            if old
                && settings_added()
                    .iter()
                    .any(|(k, _)| !table.contains_key(*k))
            {
                return TrainConfig::from_recorded_toml(text, path);
            }
        }
        let parse_error = |e: toml::de::Error| {
            // One line: where, then what (toml's own text spans several lines).
            let line = e
                .span()
                .map(|span| text[..span.start.min(text.len())].matches('\n').count() + 1);
            let at = line.map(|l| format!("line {l}: ")).unwrap_or_default();
            ConfigError::Parse {
                path: path.into(),
                reason: format!("{at}{}", e.message()),
            }
        };
        let mut config: TrainConfig = toml::from_str(text).map_err(parse_error)?;
        // The keys as written. Not always a table when the configuration parsed: a TOML value
        // holds no integer above i64::MAX, which an unsigned setting still reads.
        let keys: toml::Table = toml::from_str(text).map_err(parse_error)?;
        if keys.contains_key("matched") {
            if !keys.contains_key("flat_hidden_layers") {
                config.flat_hidden_layers = if config.stacked_mlp { 3 } else { 2 };
            }
            if !keys.contains_key("in_wiring") {
                config.in_wiring = InWiring::Separate;
            }
        }
        config.validate(path)?;
        Ok(config)
    }

    /// A configuration as a checkpoint recorded it: a setting the recording build did not have
    /// takes the value that build behaved as (`settings_added`), never today's default.
    pub fn from_recorded_toml(text: &str, path: &str) -> Result<TrainConfig, ConfigError> {
        let mut table: toml::Table = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: path.into(),
            reason: e.message().to_string(),
        })?;
        for (key, recorded_default) in settings_added() {
            if !table.contains_key(key) {
                table.insert(key.into(), recorded_default);
            }
        }
        TrainConfig::from_toml(&table.to_string(), path)
    }

    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a config serialises")
    }

    pub fn validate(&self, path: &str) -> Result<(), ConfigError> {
        let bad = |field: &'static str, value: String, reason: &str| {
            Err(ConfigError::Invalid {
                path: path.into(),
                field,
                value,
                reason: reason.into(),
            })
        };
        if self.goal_kind == GoalKind::Continuous && self.scenario != TransferScenario::None {
            return bad(
                "scenario",
                format!("{:?}", self.scenario),
                "the transfer scenarios use semantic goals",
            );
        }
        if !(2..=3).contains(&self.node_factor) {
            return bad("node_factor", self.node_factor.to_string(), "2 or 3");
        }
        if !(2..=3).contains(&self.flat_hidden_layers) {
            return bad(
                "flat_hidden_layers",
                self.flat_hidden_layers.to_string(),
                "2 or 3",
            );
        }
        if !(1..=256).contains(&self.workers) {
            return bad("workers", self.workers.to_string(), "1..=256");
        }
        for (field, p) in [
            ("self_eval_p", self.self_eval_p),
            ("biased_reset_p", self.biased_reset_p),
            ("semantic_stacked_reset_p", self.semantic_stacked_reset_p),
            ("air_target_p", self.air_target_p),
            ("random_action_p", self.random_action_p),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return bad(field, p.to_string(), "a probability");
            }
        }
        if self.semantic_stacked_reset_p > 0.0 && self.goal_kind != GoalKind::Semantic {
            return bad(
                "semantic_stacked_reset_p",
                self.semantic_stacked_reset_p.to_string(),
                "0 with continuous goals (their biased reset is biased_reset_p)",
            );
        }
        if self.air_target_p > 0.0 && !air_targets_allowed(self.goal_kind, self.n_blocks) {
            return bad(
                "air_target_p",
                self.air_target_p.to_string(),
                "0 unless goals are continuous and n_blocks is 1 (air targets lift one block)",
            );
        }
        if self.cycles_per_epoch == 0 {
            return bad("cycles_per_epoch", "0".into(), "at least 1");
        }
        if self.buffer_episodes == 0 {
            return bad("buffer_episodes", "0".into(), "at least 1");
        }
        if !(1..=6).contains(&self.n_blocks) {
            return bad("n_blocks", self.n_blocks.to_string(), "1..=6");
        }
        // One block is a push task (Fetch's Push): no pairs, so no semantic entries and no
        // edges for the graph networks.
        if self.n_blocks == 1 && (self.goal_kind != GoalKind::Continuous || self.arch != Arch::Flat)
        {
            return bad(
                "n_blocks",
                "1".into(),
                "2..=6 (one block needs goal_kind = \"continuous\" and arch = \"flat\")",
            );
        }
        if self.batch_size == 0 || self.batch_size > 65_536 {
            return bad("batch_size", self.batch_size.to_string(), "1..=65536");
        }
        if self.episode_steps == 0 || self.episode_steps > 10_000 {
            return bad("episode_steps", self.episode_steps.to_string(), "1..=10000");
        }
        if !(0.0..=1.0).contains(&self.her_future_p) {
            return bad(
                "her_future_p",
                self.her_future_p.to_string(),
                "a probability",
            );
        }
        if !(0.0..1.0).contains(&self.gamma) {
            return bad("gamma", self.gamma.to_string(), "in [0, 1)");
        }
        if self.curriculum_min_outcomes >= crate::learn::train::curriculum::WINDOW {
            return bad(
                "curriculum_min_outcomes",
                self.curriculum_min_outcomes.to_string(),
                "below the 1000-outcome window (0: scaled with the workers)",
            );
        }
        if !(self.lr > 0.0 && self.lr.is_finite()) {
            return bad("lr", self.lr.to_string(), "positive");
        }
        if !(0.0..=1.0).contains(&self.polyak) {
            return bad("polyak", self.polyak.to_string(), "in [0, 1]");
        }
        // A tuned weight is learned as its logarithm: it starts above zero.
        let alpha_ok =
            self.alpha.is_finite() && (self.alpha > 0.0 || (self.alpha == 0.0 && !self.tune_alpha));
        if !alpha_ok {
            let reason = if self.tune_alpha {
                "positive"
            } else {
                "0 or more"
            };
            return bad("alpha", self.alpha.to_string(), reason);
        }
        // The update counts modulo this (a zero divides by zero).
        if !(1..=1_000_000_000).contains(&self.target_update_every) {
            return bad(
                "target_update_every",
                self.target_update_every.to_string(),
                "1..=1000000000",
            );
        }
        // The large counts are bounded so that the configuration written into a run directory
        // and a checkpoint reads back: a TOML value holds no integer above i64::MAX.
        if self.buffer_episodes > 10_000_000 {
            return bad(
                "buffer_episodes",
                self.buffer_episodes.to_string(),
                "1..=10000000",
            );
        }
        if self.eval_goals_per_class > 100_000 {
            return bad(
                "eval_goals_per_class",
                self.eval_goals_per_class.to_string(),
                "0..=100000",
            );
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_shipped_preset_parses() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs");
        let mut n = 0;
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            let text = std::fs::read_to_string(&path).unwrap();
            TrainConfig::from_toml(&text, &path.display().to_string()).unwrap();
            n += 1;
        }
        assert!(n >= 5);
    }

    /// Regression: `target_update_every = 0` validated, and the first update then took the
    /// update count modulo zero (a panic in `sac.rs`). Each setting that no update can run
    /// with, or that the run directory's `config.toml` could not hold, is refused by name.
    #[test]
    fn regression_a_target_update_every_of_zero_is_refused_not_divided_by() {
        for (line, field) in [
            ("target_update_every = 0", "target_update_every"),
            (
                "target_update_every = 9223372036854775807",
                "target_update_every",
            ),
            ("polyak = 1.5", "polyak"),
            ("polyak = nan", "polyak"),
            ("alpha = -0.1", "alpha"),
            ("alpha = inf", "alpha"),
            ("alpha = 0.0\ntune_alpha = true", "alpha"),
            ("buffer_episodes = 9223372036854775807", "buffer_episodes"),
            ("eval_goals_per_class = 100001", "eval_goals_per_class"),
        ] {
            match TrainConfig::from_toml(line, "t.toml") {
                Err(ConfigError::Invalid { path, field: f, .. }) => {
                    assert_eq!((path.as_str(), f), ("t.toml", field), "{line}")
                }
                other => panic!("{line}: {other:?}"),
            }
        }
        let zero_alpha = TrainConfig::from_toml("alpha = 0.0\ntune_alpha = false", "t").unwrap();
        assert_eq!(zero_alpha.alpha, 0.0, "no entropy term: allowed");
    }

    #[test]
    fn air_targets_are_refused_unless_goals_are_continuous_on_one_block() {
        let one_block = "goal_kind = \"continuous\"\narch = \"flat\"\nn_blocks = 1\n";
        let c = TrainConfig::from_toml(&format!("{one_block}air_target_p = 0.5"), "t").unwrap();
        assert_eq!(c.air_target_p, 0.5);
        assert!(c.to_toml().contains("air_target_p = 0.5"));
        assert!(!TrainConfig::default().to_toml().contains("air_target_p"));
        for text in [
            "goal_kind = \"continuous\"\nn_blocks = 2\nair_target_p = 0.5".to_string(),
            "goal_kind = \"semantic\"\nn_blocks = 2\nair_target_p = 0.5".to_string(),
            format!("{one_block}air_target_p = 1.5"),
        ] {
            match TrainConfig::from_toml(&text, "t.toml") {
                Err(ConfigError::Invalid { field, .. }) => assert_eq!(field, "air_target_p"),
                other => panic!("{text}: {other:?}"),
            }
        }
    }

    #[test]
    fn every_shipped_preset_names_every_setting() {
        // So that none is read with the older keys' meaning, nor falls back on a default.
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs");
        let all: toml::Table = toml::from_str(&TrainConfig::default().to_toml()).unwrap();
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            let keys: toml::Table =
                toml::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
            let missing: Vec<&String> = all.keys().filter(|k| !keys.contains_key(*k)).collect();
            assert!(missing.is_empty(), "{}: {missing:?}", path.display());
            assert!(!keys.contains_key("matched"), "{}", path.display());
        }
    }

    #[test]
    fn the_defaults_are_the_papers_agents() {
        let c = TrainConfig::default();
        assert!(c.stacked_mlp);
        assert_eq!(c.flat_hidden_layers, 2);
        assert_eq!(c.in_wiring, InWiring::Shared);
        let d = c.dims();
        assert!(d.stacked_mlp && d.flat_hidden_layers == 2 && d.in_wiring == InWiring::Shared);
        // A configuration that does not name them gets them too.
        let read = TrainConfig::from_toml("arch = \"in\"\n", "x").unwrap();
        assert_eq!(read.dims(), d);
    }

    /// A configuration as written before the stacked MLP, Flat's layers and IN's wiring were
    /// settings of their own (the whole file, as checkpoints and run directories hold it).
    fn legacy(arch: &str, matched: bool) -> String {
        let new = TrainConfig {
            arch: arch.parse().unwrap(),
            ..TrainConfig::default()
        }
        .to_toml();
        let mut lines: Vec<String> = new
            .lines()
            .filter(|l| {
                !["stacked_mlp", "flat_hidden_layers", "in_wiring"]
                    .iter()
                    .any(|k| l.starts_with(&format!("{k} =")))
            })
            .map(str::to_string)
            .collect();
        lines.push(format!("matched = {matched}"));
        lines.join("\n")
    }

    #[test]
    fn older_configurations_build_the_networks_they_were_written_with() {
        let read = |arch: &str, matched: bool| TrainConfig::from_toml(&legacy(arch, matched), "x");
        // `matched` stacked RN's and DS's MLP and gave Flat its third layer; IN was separate.
        for (arch, matched, stacked, layers) in [
            ("rn", false, false, 2),
            ("rn", true, true, 3),
            ("ds", false, false, 2),
            ("flat", true, true, 3),
            ("flat", false, false, 2),
        ] {
            let c = read(arch, matched).unwrap();
            assert_eq!(
                (c.stacked_mlp, c.flat_hidden_layers, c.in_wiring),
                (stacked, layers, InWiring::Separate),
                "{arch} matched = {matched}"
            );
        }
        // The parameter counts of those builds (5 blocks, semantic goals, positions, 2x).
        let counts = |arch: &str, matched: bool| {
            let c = read(arch, matched).unwrap();
            crate::learn::agent::param_counts(c.arch, c.dims(), c.pooling)
        };
        assert_eq!(counts("flat", true), (163_336, 325_122));
        assert_eq!(counts("rn", false), (46_758, 60_320));
        assert_eq!(counts("in", false), (115_066, 193_670));
        // A named new key wins over the older meaning.
        let text = legacy("flat", true) + "\nflat_hidden_layers = 2\nin_wiring = \"shared\"\n";
        let c = TrainConfig::from_toml(&text, "x").unwrap();
        assert_eq!((c.flat_hidden_layers, c.in_wiring), (2, InWiring::Shared));
        // Both names of one setting are one too many.
        let text = legacy("rn", true) + "\nstacked_mlp = true\n";
        assert!(TrainConfig::from_toml(&text, "x").is_err());
    }

    #[test]
    fn defaults_round_trip_and_bad_fields_are_named() {
        let c = TrainConfig::default();
        assert_eq!(TrainConfig::from_toml(&c.to_toml(), "x").unwrap(), c);
        let err = TrainConfig::from_toml("arch = \"rn\"\nbatch_sise = 3\n", "my.toml")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("my.toml") && err.contains("batch_sise"),
            "{err}"
        );
        let err = TrainConfig::from_toml("arch = \"resnet\"\n", "my.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("arch"), "{err}");
    }

    #[test]
    fn a_recorded_config_without_a_later_setting_gets_the_value_it_ran_with() {
        let mut c = TrainConfig::default();
        let mut table: toml::Table = toml::from_str(&c.to_toml()).unwrap();
        for (key, _) in settings_added() {
            table.remove(key);
        }
        let old = TrainConfig::from_recorded_toml(&table.to_string(), "ckpt").unwrap();
        c.hand_command = HandCommand::Accumulated;
        c.cycle_reset = CycleReset::Fresh;
        c.self_eval_trained = false;
        c.goal_norm_relabelled = false;
        c.lp_per_epoch = false;
        c.replay_absent_class_uniform = false;
        c.curriculum_min_outcomes = 42;
        c.base_clear_of_gripper = false;
        assert_eq!(old, c);
        // A config that has them keeps them.
        let now = TrainConfig::default();
        assert_eq!(
            TrainConfig::from_recorded_toml(&now.to_toml(), "ckpt").unwrap(),
            now
        );
    }

    #[test]
    fn an_old_run_file_reruns_the_run_it_describes() {
        // reports/learning/s3-rn-30m.toml predates every setting added since: it names
        // `matched` and none of them.
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("reports/learning/s3-rn-30m.toml");
        let c = TrainConfig::from_toml(&std::fs::read_to_string(&path).unwrap(), "s3").unwrap();
        assert_eq!(c.hand_command, HandCommand::Accumulated);
        assert_eq!(c.cycle_reset, CycleReset::Fresh);
        assert!(!c.stacked_mlp && !c.self_eval_trained && !c.lp_per_epoch);
        assert_eq!(c.curriculum_min_outcomes, 42);
    }
}
