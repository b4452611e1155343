//! The files a run writes: results.json (every field) and eval.csv (one line per episode, for
//! a spreadsheet), each written whole.

use std::path::Path;

use thiserror::Error;

use crate::run::{ExperimentResults, RunResult};

/// A record file that could not be read or written.
#[derive(Debug, Error)]
pub enum FileError {
    /// The file system refused.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// results.json did not parse (or could not be serialised).
    #[error("{path}: {source}")]
    Json {
        /// The file.
        path: String,
        /// Why.
        source: serde_json::Error,
    },
    /// eval.csv could not be written.
    #[error("{path}: {source}")]
    Csv {
        /// The file.
        path: String,
        /// Why.
        source: csv::Error,
    },
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> FileError + '_ {
    move |source| FileError::Io { path: path.display().to_string(), source }
}

/// Reads a results.json.
pub fn read_results(path: &Path) -> Result<ExperimentResults, FileError> {
    let text = std::fs::read_to_string(path).map_err(io(path))?;
    serde_json::from_str(&text).map_err(|source| FileError::Json { path: path.display().to_string(), source })
}

/// results.json's text.
pub fn results_json(results: &ExperimentResults) -> Result<Vec<u8>, FileError> {
    serde_json::to_vec_pretty(results).map_err(|source| FileError::Json { path: "results.json".into(), source })
}

/// The columns of eval.csv.
pub const EVAL_CSV_COLUMNS: [&str; 12] = [
    "episode",
    "eval_cost",
    "reference",
    "ratio",
    "train_seconds",
    "samples",
    "interval_min",
    "interval_mean",
    "interval_max",
    "collect_seconds",
    "attempts",
    "wall_seconds",
];

/// eval.csv's text of `run`: one line per episode (an empty field was not measured).
pub fn eval_csv(run: &RunResult) -> Result<Vec<u8>, FileError> {
    let err = |source| FileError::Csv { path: "eval.csv".into(), source };
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record(EVAL_CSV_COLUMNS).map_err(err)?;
    let reference = run.reference();
    for e in &run.episodes {
        let iv = e.intervals;
        let row = (
            e.episode,
            e.eval_cost,
            reference,
            e.eval_cost / reference,
            e.train_seconds,
            e.samples,
            iv.map(|i| i.min),
            iv.map(|i| i.mean),
            iv.map(|i| i.max),
            e.collect_seconds,
            e.attempts,
            e.wall_seconds,
        );
        w.serialize(row).map_err(err)?;
    }
    w.into_inner().map_err(|e| FileError::Io { path: "eval.csv".into(), source: e.into_error() })
}
