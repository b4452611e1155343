//! What the learner reports: the per-episode line, eval.csv and results.json (core's schema).

use anyhow::Result;
use timeless_core::record::{EpisodeResult, ExperimentResults, RunResult};
use timeless_msgs::PlantSpec;

use crate::checkpoint::{write_atomic, EpisodeRow, State};
use crate::LearnerNodeConfig;

/// The table's header line.
pub const HEADER: &str = "episode  eval_cost      optimum        ratio    interval min/mean/max (ms)  samples";

/// One line of the per-episode table.
pub fn line(row: &EpisodeRow) -> String {
    format!(
        "{:>7}  {:<13.6} {:<13.6} {:<8.4} {:>6.2} / {:>6.2} / {:>6.2}           {}",
        row.episode,
        row.eval_cost,
        row.optimum,
        row.eval_cost / row.optimum,
        row.interval_min * 1e3,
        row.interval_mean * 1e3,
        row.interval_max * 1e3,
        row.samples
    )
}

/// Rewrites eval.csv and results.json (both are small: one row per episode).
pub fn write(config: &LearnerNodeConfig, spec: &PlantSpec, state: &State) -> Result<()> {
    let mut csv = String::from(
        "episode,eval_cost,optimum,ratio,train_seconds,samples,interval_min,interval_mean,interval_max,collect_seconds,attempts\n",
    );
    for r in &state.rows {
        csv.push_str(&format!(
            "{},{},{},{},{},{},{},{},{},{},{}\n",
            r.episode,
            r.eval_cost,
            r.optimum,
            r.eval_cost / r.optimum,
            r.train_seconds,
            r.samples,
            r.interval_min,
            r.interval_mean,
            r.interval_max,
            r.collect_seconds,
            r.attempts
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
            err: config.err,
            intervals: config.intervals.to_string(),
            seed: config.seed,
            optimum: refs.map_or(f64::NAN, |r| r.optimum),
            static_optimum: refs.map_or(f64::NAN, |r| r.static_optimum),
            zero_cost: refs.map_or(f64::NAN, |r| r.zero_cost),
            episodes: state
                .rows
                .iter()
                .map(|r| EpisodeResult {
                    episode: r.episode as usize,
                    eval_cost: r.eval_cost,
                    train_seconds: r.train_seconds,
                    zoh_eval_cost: None,
                })
                .collect(),
        }],
    };
    write_atomic(&config.out.join("results.json"), &serde_json::to_vec_pretty(&results)?)
}
