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
    /// J* (finite-horizon Riccati optimum).
    pub optimum: f64,
    /// Cost of the best static linear gain.
    pub static_optimum: f64,
    /// J(u = 0).
    pub zero_cost: f64,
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
}

impl RunResult {
    /// eval_cost / optimum of the last episode.
    pub fn final_ratio(&self) -> f64 {
        self.episodes.last().map_or(f64::NAN, |e| e.eval_cost / self.optimum)
    }

    /// (J − J*) / (J(0) − J*) of the last episode.
    pub fn final_regret(&self) -> f64 {
        self.episodes.last().map_or(f64::NAN, |e| (e.eval_cost - self.optimum) / (self.zero_cost - self.optimum))
    }

    /// Mean training seconds per episode.
    pub fn mean_train_seconds(&self) -> f64 {
        self.episodes.iter().map(|e| e.train_seconds).sum::<f64>() / self.episodes.len().max(1) as f64
    }
}
