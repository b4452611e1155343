//! What the learner reports: the per-episode line, eval.csv and results.json (core's schema).

use anyhow::Result;
use timeless_core::record::{EpisodeResult, ExperimentResults, RunResult};
use timeless_msgs::{ControllerSpec, PerceptionSpec, PlantSpec};

use crate::checkpoint::{write_atomic, EpisodeRow, State};
use crate::LearnerNodeConfig;

/// The table's header line.
pub const HEADER: &str = "episode  eval_cost      reference      ratio    interval min/mean/max (ms)  samples";

/// One line of the per-episode table.
pub fn line(row: &EpisodeRow) -> String {
    format!(
        "{:>7}  {:<13.6} {:<13.6} {:<8.4} {:>6.2} / {:>6.2} / {:>6.2}           {}",
        row.episode,
        row.eval_cost,
        row.reference,
        row.eval_cost / row.reference,
        row.interval_min * 1e3,
        row.interval_mean * 1e3,
        row.interval_max * 1e3,
        row.samples
    )
}

/// The other nodes' specifications a run records.
pub struct Specs<'a> {
    /// The plant's.
    pub plant: &'a PlantSpec,
    /// Perception's.
    pub perception: &'a PerceptionSpec,
    /// The controller's.
    pub controller: &'a ControllerSpec,
}

/// Rewrites eval.csv and results.json (both are small: one row per episode).
pub fn write(config: &LearnerNodeConfig, specs: &Specs, state: &State) -> Result<()> {
    let (spec, perception) = (specs.plant, specs.perception);
    let mut csv = String::from(
        "episode,eval_cost,reference,ratio,train_seconds,samples,interval_min,interval_mean,interval_max,collect_seconds,attempts,wall_seconds\n",
    );
    for r in &state.rows {
        csv.push_str(&format!(
            "{},{},{},{},{},{},{},{},{},{},{},{}\n",
            r.episode,
            r.eval_cost,
            r.reference,
            r.eval_cost / r.reference,
            r.train_seconds,
            r.samples,
            r.interval_min,
            r.interval_mean,
            r.interval_max,
            r.collect_seconds,
            r.attempts,
            r.wall_seconds.unwrap_or(f64::NAN)
        ));
    }
    write_atomic(&config.out.join("eval.csv"), csv.as_bytes())?;
    let refs = state.references;
    let results = ExperimentResults {
        experiment: "stack".into(),
        runs: vec![RunResult {
            method: config.method.name().into(),
            n: spec.n,
            m: spec.m,
            dt: spec.dt,
            err: perception.err,
            intervals: perception.intervals.clone(),
            seed: config.seed,
            simulator: spec.simulator.clone(),
            model: config.learner.model.name(),
            optimum: refs.and_then(|r| r.optimum),
            static_optimum: refs.and_then(|r| r.static_optimum),
            zero_cost: refs.and_then(|r| r.zero_cost),
            reference_cost: refs.and_then(|r| r.reference_cost),
            latency_dist: perception.latency_dist.clone(),
            obs_noise: perception.obs_noise,
            derivatives: (config.learner.derivatives != timeless_core::learner::Derivatives::Exact)
                .then(|| config.learner.derivatives.name().to_string()),
            compensate: Some(specs.controller.compensate.clone()),
            robots: config.robots,
            episodes: state
                .rows
                .iter()
                .map(|r| EpisodeResult {
                    episode: r.episode as usize,
                    eval_cost: r.eval_cost,
                    train_seconds: r.train_seconds,
                    zoh_eval_cost: None,
                    max_deviation: r.max_deviation.clone(),
                    eval_latency: r.eval_latency.map(|l| l.cost),
                    eval_latency_se: r.eval_latency.map(|l| l.std_error),
                    eval_latency_compensated: r.eval_latency.and_then(|l| l.compensated),
                    eval_no_latency: r.eval_latency.and_then(|l| l.no_latency),
                    policy_steps: r.policy_steps,
                    ridge_lambda: r.ridge_lambda,
                    eval_sampled: None,
                    eval_sampled_se: None,
                    model_fit: r.model_fit,
                    samples: Some(r.samples),
                    wall_seconds: r.wall_seconds,
                })
                .collect(),
        }],
    };
    write_atomic(&config.out.join("results.json"), &serde_json::to_vec_pretty(&results)?)
}
