//! One learner on one task, and a whole experiment: the schema of results.json, written by the
//! in-process experiments and by the learner node alike; field names are fixed.

use serde::{Deserialize, Serialize};

use crate::episode::EpisodeResult;

/// The costs an evaluation is normalised by; each is absent where the plant knows none.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct References {
    /// J* (the optimum over all policies), where a closed form exists.
    pub optimum: Option<f64>,
    /// The best static linear gain's cost.
    pub static_optimum: Option<f64>,
    /// J(u = 0).
    pub zero_cost: Option<f64>,
    /// What eval is reported against: J* for LQR; for a nonlinear plant the cost of the LQR gain
    /// of its linearisation at the set point, evaluated on the plant itself.
    pub reference_cost: Option<f64>,
}

impl References {
    /// `cost` / the reference cost (NaN when there is none).
    pub fn ratio(&self, cost: f64) -> f64 {
        self.reference_cost.map_or(f64::NAN, |r| cost / r)
    }
}

/// A whole experiment's output (`results.json`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ExperimentResults {
    /// "exp1", "exp2", "stack", …
    pub experiment: String,
    /// One entry per (method, task, interval setting, seed).
    pub runs: Vec<RunResult>,
}

/// What identifies a run: the learner, the task and the intervals it was collected at (its
/// fields lead every run of results.json, in this order).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunSetup {
    /// "ct", "dt", "dt-euler" or "ce".
    pub method: String,
    /// State dimension.
    pub n: usize,
    /// Control dimension.
    pub m: usize,
    /// Nominal control interval.
    pub dt: f64,
    /// Interval error rate e.
    pub err: f64,
    /// Interval family: "uniform", "exponential" or "normal".
    pub intervals: String,
    /// Task seed.
    pub seed: u64,
    /// The plant (`lqr`, `cartpole`, `mujoco-cartpole`, …).
    #[serde(default = "lqr")]
    pub simulator: String,
    /// The learner's dynamics model (`affine`, `mlp:H`).
    #[serde(default = "affine")]
    pub model: String,
}

/// One learner on one task.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunResult {
    /// The learner, the task and the intervals.
    #[serde(flatten)]
    pub setup: RunSetup,
    /// J*, the best static gain, J(0) and the reference, as the plant declared them.
    #[serde(flatten)]
    pub references: References,
    /// Perception's latency distribution, when it ran a pipeline.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub latency_dist: Option<String>,
    /// Where the ẋ labels came from, when not the plant's exact ẋ (`fd`, `none`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub derivatives: Option<String>,
    /// Standard deviation of the measurement noise on observed states, when there was some.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub obs_noise: Option<f64>,
    /// The controller's latency compensation (`none` or `model`), when the stack recorded it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub compensate: Option<String>,
    /// A fleet's size: this many robots fed the one learner (absent: one robot).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robots: Option<u64>,
    /// Over the stack: the wall seconds the plant took to compute the references recorded here
    /// (absent in process).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub references_seconds: Option<f64>,
    /// Per-episode evaluation.
    pub episodes: Vec<EpisodeResult>,
}

fn lqr() -> String {
    "lqr".into()
}

fn affine() -> String {
    "affine".into()
}

impl RunResult {
    /// The run `setup` describes, normalised by `references`, with no episodes yet.
    pub fn new(setup: RunSetup, references: References) -> Self {
        Self {
            setup,
            references,
            latency_dist: None,
            derivatives: None,
            obs_noise: None,
            compensate: None,
            robots: None,
            references_seconds: None,
            episodes: Vec::new(),
        }
    }

    /// The cost evals are reported against: reference_cost, else J* (older files).
    pub fn reference(&self) -> f64 {
        self.references.reference_cost.or(self.references.optimum).unwrap_or(f64::NAN)
    }

    /// eval_cost / reference of the last episode.
    pub fn final_ratio(&self) -> f64 {
        self.episodes.last().map_or(f64::NAN, |e| e.eval_cost / self.reference())
    }

    /// eval_cost / reference of every episode.
    pub fn ratios(&self) -> Vec<f64> {
        self.episodes.iter().map(|e| e.eval_cost / self.reference()).collect()
    }

    /// Policy steps skipped (backtracked) over the run, where recorded.
    pub fn skipped_steps(&self) -> usize {
        self.episodes.iter().filter_map(|e| e.policy_steps).map(|t| t.skipped + t.rises).sum()
    }

    /// Episodes after which the policy did not change: every policy step was skipped, or the
    /// eval is bit-identical to the previous episode's (a method that stopped learning).
    pub fn stalled_episodes(&self) -> usize {
        let no_update = |e: &EpisodeResult| e.policy_steps.is_some_and(|t| t.skipped + t.rises >= t.steps);
        // Only learners with a policy step can stall (CE's gain is recomputed, and an exact
        // model legitimately gives the same one every episode).
        let stepping = |e: &EpisodeResult| e.policy_steps.is_some();
        let same = self
            .episodes
            .windows(2)
            .filter(|w| stepping(&w[1]) && (w[1].eval_cost == w[0].eval_cost || no_update(&w[1])))
            .count();
        same + usize::from(self.episodes.first().is_some_and(no_update))
    }

    /// (J − J_ref) / (J(0) − J_ref) of the last episode.
    pub fn final_regret(&self) -> f64 {
        let (r, z) = (self.reference(), self.references.zero_cost.unwrap_or(f64::NAN));
        self.episodes.last().map_or(f64::NAN, |e| (e.eval_cost - r) / (z - r))
    }

    /// Mean training seconds per episode.
    pub fn mean_train_seconds(&self) -> f64 {
        self.episodes.iter().map(|e| e.train_seconds).sum::<f64>() / self.episodes.len().max(1) as f64
    }
}
