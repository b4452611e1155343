//! An experiment's results.json as a recording: the same cost entities a stack run has, one
//! group per run, so in-process experiments and stack runs open the same way.

use std::path::Path;

use anyhow::Result;
use timeless_record::ExperimentResults;

use crate::machine::{Record, Stamp};

/// The records of every run of `results`: eval cost, J* and the best static gain per episode,
/// under `cost/<method>-n<n>-m<m>-dt<dt>-<intervals>-e<err>-s<seed>/`.
pub fn records(results: &ExperimentResults) -> Vec<Record> {
    let mut out = Vec::new();
    for run in &results.runs {
        let label = format!(
            "{}-n{}-m{}-dt{}-{}-e{}-s{}",
            run.setup.method,
            run.setup.n,
            run.setup.m,
            run.setup.dt,
            run.setup.intervals,
            run.setup.err,
            run.setup.seed
        );
        for (name, series) in [
            ("eval", "eval cost"),
            ("optimum", "J* (optimum)"),
            ("static_optimum", "best static gain"),
            ("reference", "reference cost"),
        ] {
            out.push(Record::Style {
                path: format!("cost/{label}/{name}"),
                name: format!("{label} {series}"),
                color: match name {
                    "eval" => [31, 119, 180, 255],
                    "optimum" => [44, 160, 44, 255],
                    "reference" => [214, 39, 40, 255],
                    _ => [255, 127, 14, 255],
                },
            });
        }
        for ep in &run.episodes {
            let stamp = Stamp { sim_time: None, episode: ep.episode, wall_ns: 0 };
            let refs = &run.references;
            let reference = refs.reference_cost.filter(|_| refs.optimum.is_none());
            for (name, value) in [
                ("eval", Some(ep.eval_cost)),
                ("optimum", refs.optimum),
                ("static_optimum", refs.static_optimum),
                ("reference", reference),
            ] {
                if let Some(value) = value {
                    out.push(Record::Scalar { path: format!("cost/{label}/{name}"), stamp, value });
                }
            }
        }
    }
    out
}

/// Reads a results.json.
pub fn read(path: &Path) -> Result<ExperimentResults> {
    Ok(timeless_record::files::read_results(path)?)
}
