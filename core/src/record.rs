//! The one results schema (`results.json`), written by the in-process experiments and by the
//! learner node alike; field names are fixed.

use serde::{Deserialize, Serialize};

/// A whole experiment's output.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ExperimentResults {
    /// "exp1" or "exp2".
    pub experiment: String,
    /// One entry per (method, task, interval setting, seed).
    pub runs: Vec<RunResult>,
}

/// One learner on one task.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunResult {
    /// "ct", "dt" or "ce".
    pub method: String,
    /// State dimension.
    pub n: usize,
    /// Control dimension.
    pub m: usize,
    /// Nominal control interval.
    pub dt: f64,
    /// Interval error rate e.
    pub err: f64,
    /// "uniform" or "exponential".
    pub intervals: String,
    /// Task seed.
    pub seed: u64,
    /// The plant (`lqr`, `cartpole`, `mujoco-cartpole`, …).
    #[serde(default = "lqr")]
    pub simulator: String,
    /// The learner's dynamics model (`affine`, `mlp:H`).
    #[serde(default = "affine")]
    pub model: String,
    /// J* (finite-horizon Riccati optimum), where a closed form exists.
    pub optimum: Option<f64>,
    /// Cost of the best static linear gain, where known.
    pub static_optimum: Option<f64>,
    /// J(u = 0).
    pub zero_cost: Option<f64>,
    /// What eval is compared with: J* for LQR; for a nonlinear plant the cost of the LQR gain of
    /// its linearisation at the set point, on the plant itself.
    #[serde(default)]
    pub reference_cost: Option<f64>,
    /// Perception's latency distribution, when it ran a pipeline.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub latency_dist: Option<String>,
    /// Where the ẋ labels came from, when not the plant's exact ẋ (`fd`).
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
    /// Per-episode evaluation.
    pub episodes: Vec<EpisodeResult>,
}

/// One episode's evaluation.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EpisodeResult {
    /// Episode index from 0.
    pub episode: usize,
    /// True expected cost of the policy after the episode.
    pub eval_cost: f64,
    /// Seconds spent on model fitting and policy learning.
    pub train_seconds: f64,
    /// Consistent intervals only: the cost when the policy acts through the environment's own
    /// zero-order hold at dt (sampled-data), instead of continuously. Absent for CE.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub zoh_eval_cost: Option<f64>,
    /// max |x_i − x*_i| over the plant's evaluation rollouts, where it computed them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_deviation: Option<Vec<f64>>,
    /// The cost acting through perception's pipeline (stale states), where the plant scored it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub eval_latency: Option<f64>,
    /// Its standard error.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub eval_latency_se: Option<f64>,
    /// The same with model-based compensation by the policy's model.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub eval_latency_compensated: Option<f64>,
    /// The same policy through the same capture with zero latency.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub eval_no_latency: Option<f64>,
    /// What this episode's policy learning did: steps skipped (backtracked), cost rises, clipped
    /// gradients, damped steps, accepted and rejected solver steps (CT and DT).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub policy_steps: Option<crate::learner::StepTally>,
    /// The ridge penalty of this episode's model fit (relative to the features' scale; GCV's
    /// choice by default).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ridge_lambda: Option<f64>,
    /// The policy acting through a zero-order hold at intervals drawn from the run's own
    /// distribution (64 sequences, exact per sequence; the final episode of a static gain).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub eval_sampled: Option<f64>,
    /// Its standard error over the sequences.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub eval_sampled_se: Option<f64>,
    /// What the trajectory-matching model fit did (`--derivatives none`): its steps, rejected
    /// steps, the start's and the end's Σ‖r‖², and whether it converged.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model_fit: Option<crate::model::FlowFitReport>,
    /// Observations this update learned from (a fleet's: every robot's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub samples: Option<u64>,
    /// Stack runs: wall seconds from the first episode's Start to this evaluation.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wall_seconds: Option<f64>,
}

fn lqr() -> String {
    "lqr".into()
}

fn affine() -> String {
    "affine".into()
}

impl RunResult {
    /// The cost evals are reported against: reference_cost, else J* (older files).
    pub fn reference(&self) -> f64 {
        self.reference_cost.or(self.optimum).unwrap_or(f64::NAN)
    }

    /// eval_cost / reference of the last episode.
    pub fn final_ratio(&self) -> f64 {
        self.episodes.last().map_or(f64::NAN, |e| e.eval_cost / self.reference())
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
        let (r, z) = (self.reference(), self.zero_cost.unwrap_or(f64::NAN));
        self.episodes.last().map_or(f64::NAN, |e| (e.eval_cost - r) / (z - r))
    }

    /// Mean training seconds per episode.
    pub fn mean_train_seconds(&self) -> f64 {
        self.episodes.iter().map(|e| e.train_seconds).sum::<f64>() / self.episodes.len().max(1) as f64
    }
}
