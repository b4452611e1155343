//! What the learner reports: the per-episode line, eval.csv and results.json (the record's
//! schema), from the one row type.

use anyhow::Result;
use timeless_core::learner::LearnerConfig;
use timeless_msgs::{ControllerSpec, PerceptionSpec, PlantSpec};
use timeless_record::{files, EpisodeResult, ExperimentResults, References, RunResult, RunSetup};

use crate::checkpoint::{write_atomic, State};
use crate::LearnerNodeConfig;

/// The table's header line.
pub const HEADER: &str = "episode  eval_cost      reference      ratio    interval min/mean/max (ms)  samples";

/// One line of the per-episode table.
pub fn line(row: &EpisodeResult, refs: &References) -> String {
    let reference = refs.reference_cost.unwrap_or(f64::NAN);
    let iv = row.intervals.map_or([f64::NAN; 3], |i| [i.min, i.mean, i.max]);
    format!(
        "{:>7}  {:<13.6} {:<13.6} {:<8.4} {:>6.2} / {:>6.2} / {:>6.2}           {}",
        row.episode,
        row.eval_cost,
        reference,
        row.eval_cost / reference,
        iv[0] * 1e3,
        iv[1] * 1e3,
        iv[2] * 1e3,
        row.samples.unwrap_or(0)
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

/// The run so far, as results.json records it (`learner`: the settings resolved for the task).
pub fn run_record(config: &LearnerNodeConfig, learner: &LearnerConfig, specs: &Specs, state: &State) -> RunResult {
    let (spec, perception) = (specs.plant, specs.perception);
    let setup = RunSetup {
        method: config.method.name().into(),
        simulator: spec.simulator.clone(),
        model: learner.model.name(),
        n: spec.n,
        m: spec.m,
        dt: spec.dt,
        err: perception.err,
        intervals: perception.intervals.clone(),
        seed: config.seed,
    };
    let mut run = RunResult::new(setup, state.references.unwrap_or_default());
    run.references_seconds = state.references_seconds;
    run.latency_dist = perception.latency_dist.clone();
    run.obs_noise = perception.obs_noise;
    run.derivatives = (learner.derivatives != timeless_core::learner::Derivatives::Exact)
        .then(|| learner.derivatives.name().to_string());
    run.compensate = Some(specs.controller.compensate.clone());
    run.robots = config.robots;
    run.episodes = state.rows.clone();
    run
}

/// Rewrites eval.csv and results.json (both are small: one row per episode).
pub fn write(config: &LearnerNodeConfig, learner: &LearnerConfig, specs: &Specs, state: &State) -> Result<()> {
    let run = run_record(config, learner, specs, state);
    write_atomic(&config.out.join("eval.csv"), &files::eval_csv(&run)?)?;
    let results = ExperimentResults { experiment: "stack".into(), runs: vec![run] };
    write_atomic(&config.out.join("results.json"), &files::results_json(&results)?)
}
