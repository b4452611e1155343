//! One episode's row: what the policy after it scored, and what producing it cost.

use serde::{Deserialize, Deserializer, Serialize};

use crate::learning::{FlowFitReport, StepTally};

/// JSON has no NaN: serde_json writes it as `null`, which reads back as NaN here.
fn f64_or_nan<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// A policy's cost acting through a perception pipeline (stale states), scored by the plant.
/// Its fields keep their results.json names (`eval_latency`, …) beside the row's others.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LatencyScore {
    /// Acting on the stale observed state.
    #[serde(rename = "eval_latency")]
    pub cost: f64,
    /// Its standard error (Monte Carlo over x0 and the latency draws).
    #[serde(rename = "eval_latency_se", deserialize_with = "f64_or_nan")]
    pub std_error: f64,
    /// Acting on the model's prediction at delivery (the controller's compensation).
    #[serde(rename = "eval_latency_compensated", default, skip_serializing_if = "Option::is_none")]
    pub compensated: Option<f64>,
    /// Through the same capture schedule with zero latency (paired draws): what the latency
    /// costs is measured against this.
    #[serde(rename = "eval_no_latency", default, skip_serializing_if = "Option::is_none")]
    pub no_latency: Option<f64>,
}

/// The control intervals an episode saw (seconds).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct IntervalStats {
    /// The smallest.
    #[serde(rename = "interval_min")]
    pub min: f64,
    /// The mean.
    #[serde(rename = "interval_mean")]
    pub mean: f64,
    /// The largest.
    #[serde(rename = "interval_max")]
    pub max: f64,
}

impl IntervalStats {
    /// Of the intervals `hs` (all zero when there are none).
    pub fn of(hs: &[f64]) -> Self {
        if hs.is_empty() {
            return Self { min: 0.0, mean: 0.0, max: 0.0 };
        }
        let (min, max) = hs.iter().fold((f64::INFINITY, 0.0f64), |(a, b), &h| (a.min(h), b.max(h)));
        Self { min, mean: hs.iter().sum::<f64>() / hs.len() as f64, max }
    }
}

/// One episode of a run: the one row type (the learner node's checkpoint, results.json,
/// eval.csv, the experiments and the tests). Absent fields were not measured in that setting.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct EpisodeResult {
    /// Episode index from 0.
    pub episode: u64,
    /// True expected cost of the policy after the episode (applied continuously, noise-free).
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
    /// The fraction of evaluation rollouts that met the plant's success criterion, where it has one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub success_rate: Option<f64>,
    /// The cost through perception's pipeline, where the plant scored it.
    #[serde(flatten)]
    pub latency: Option<LatencyScore>,
    /// What this episode's policy learning did: steps skipped (backtracked), cost rises, clipped
    /// gradients, damped steps, accepted and rejected solver steps (CT and DT).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub policy_steps: Option<StepTally>,
    /// Where this update's seconds went (prepare, fit, policy steps, selection).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub phases: Option<crate::TrainPhases>,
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
    pub model_fit: Option<FlowFitReport>,
    /// How much the model ensemble's members disagreed on this episode's new data before they
    /// were fitted on it: √(Σ Var_k f_k / Σ (ẋ − mean ẋ)²) (ensembles of two or more members).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model_spread: Option<f64>,
    /// Observations this update learned from (a fleet's: every robot's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub samples: Option<u64>,
    /// The control intervals the update's observations were delivered at.
    #[serde(flatten)]
    pub intervals: Option<IntervalStats>,
    /// Stack runs: wall seconds from Start to the last End (sim time: the stack's speed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub collect_seconds: Option<f64>,
    /// Stack runs: attempts this episode needed (1 unless it was retried).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub attempts: Option<u64>,
    /// Stack runs: wall seconds from the first episode's Start to this evaluation.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wall_seconds: Option<f64>,
}

impl EpisodeResult {
    /// Episode `episode`, not yet evaluated (its eval_cost is NaN).
    pub fn new(episode: u64) -> Self {
        Self { episode, eval_cost: f64::NAN, ..Self::default() }
    }
}
