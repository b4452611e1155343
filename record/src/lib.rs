//! timeless-record: what a run of timeless records, one type per concept. [`EpisodeResult`] is
//! the one row of an episode (the learner node's checkpoint, results.json, eval.csv, the
//! experiments and the tests all use it); [`RunResult`] is one learner on one task, built by
//! [`RunResult::new`]; [`ExperimentResults`] is a results.json. Plain data with serde: core
//! fills these rows, the nodes and the experiments write them ([`files`]).

mod episode;
pub mod files;
mod learning;
mod run;

pub use episode::{EpisodeResult, IntervalStats, LatencyScore};
pub use learning::{FlowFitReport, StepTally, TrainPhases};
pub use run::{ExperimentResults, References, RunResult, RunSetup};
