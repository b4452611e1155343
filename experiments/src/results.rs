//! results.json (the schema later issues reuse; field names are fixed), the CSV, the summary table.

use std::path::Path;

use anyhow::{Context, Result};

pub use timeless_record::{EpisodeResult, ExperimentResults, RunResult};

pub use timeless_core::stats::median;

/// Writes `results.json` and `results.csv` into `out`.
pub fn write_all(results: &ExperimentResults, out: &Path) -> Result<()> {
    std::fs::write(out.join("results.json"), timeless_record::files::results_json(results)?)
        .context("writing results.json")?;
    let mut csv = csv::Writer::from_path(out.join("results.csv")).context("creating results.csv")?;
    csv.write_record([
        "experiment",
        "method",
        "n",
        "m",
        "dt",
        "err",
        "intervals",
        "seed",
        "episode",
        "eval_cost",
        "train_seconds",
        "optimum",
        "static_optimum",
        "zero_cost",
        "ratio",
        "zoh_eval_cost",
    ])?;
    for run in &results.runs {
        for ep in &run.episodes {
            csv.write_record([
                results.experiment.clone(),
                run.setup.method.clone(),
                run.setup.n.to_string(),
                run.setup.m.to_string(),
                run.setup.dt.to_string(),
                run.setup.err.to_string(),
                run.setup.intervals.clone(),
                run.setup.seed.to_string(),
                ep.episode.to_string(),
                ep.eval_cost.to_string(),
                ep.train_seconds.to_string(),
                run.references.optimum.map(|c| c.to_string()).unwrap_or_default(),
                run.references.static_optimum.map(|c| c.to_string()).unwrap_or_default(),
                run.references.zero_cost.map(|c| c.to_string()).unwrap_or_default(),
                (ep.eval_cost / run.reference()).to_string(),
                ep.zoh_eval_cost.map(|c| c.to_string()).unwrap_or_default(),
            ])?;
        }
    }
    csv.flush().context("writing results.csv")?;
    Ok(())
}

/// Reads a results.json written by `write_all` (or by the stack's launcher).
pub fn read(path: &Path) -> Result<ExperimentResults> {
    Ok(timeless_record::files::read_results(path)?)
}

/// Prints the medians over seeds of the final eval/optimum, regret and training time.
pub fn print_summary(results: &ExperimentResults) {
    let mut groups: Vec<(String, usize, usize, f64, f64, String)> = Vec::new();
    for r in &results.runs {
        let key = (r.setup.method.clone(), r.setup.n, r.setup.m, r.setup.dt, r.setup.err, r.setup.intervals.clone());
        if !groups.contains(&key) {
            groups.push(key);
        }
    }
    println!(
        "| method | (n, m) | dt | intervals | eval/J* (median) | eval/J_static | regret | static/J* | J(0)/J* | train s/episode | ZOH eval/J* | sampled eval/J* | skipped steps | stalled episodes |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    for (method, n, m, dt, err, intervals) in groups {
        let runs: Vec<&RunResult> = results
            .runs
            .iter()
            .filter(|r| {
                r.setup.method == method
                    && (r.setup.n, r.setup.m, r.setup.dt, r.setup.err) == (n, m, dt, err)
                    && r.setup.intervals == intervals
            })
            .collect();
        let setting = if intervals == "exponential" { "exponential".to_string() } else { format!("e = {err}") };
        let ratio = median(runs.iter().map(|r| r.final_ratio()));
        let vs_static = median(runs.iter().map(|r| {
            r.episodes.last().map_or(f64::NAN, |e| e.eval_cost / r.references.static_optimum.unwrap_or(f64::NAN))
        }));
        let regret = median(runs.iter().map(|r| r.final_regret()));
        let ceiling = median(runs.iter().map(|r| r.references.static_optimum.unwrap_or(f64::NAN) / r.reference()));
        let difficulty = median(runs.iter().map(|r| r.references.zero_cost.unwrap_or(f64::NAN) / r.reference()));
        let train = median(runs.iter().map(|r| r.mean_train_seconds()));
        let zoh = median(
            runs.iter()
                .map(|r| r.episodes.last().and_then(|e| e.zoh_eval_cost).map_or(f64::NAN, |c| c / r.reference())),
        );
        let zoh = if zoh.is_nan() { "-".to_string() } else { format!("{zoh:.4}") };
        let sampled = median(
            runs.iter().map(|r| r.episodes.last().and_then(|e| e.eval_sampled).map_or(f64::NAN, |c| c / r.reference())),
        );
        let sampled = if sampled.is_nan() { "-".to_string() } else { format!("{sampled:.4}") };
        // Totals over the seeds; a stalled episode is one after which the policy did not move.
        let skipped: usize = runs.iter().map(|r| r.skipped_steps()).sum();
        let stalled: Vec<String> = runs.iter().map(|r| r.stalled_episodes().to_string()).collect();
        let flag = if runs.iter().any(|r| r.stalled_episodes() >= 3) { " ⚠ stopped updating" } else { "" };
        println!(
            "| {method} | ({n}, {m}) | {dt} | {setting} | {ratio:.4} | {vs_static:.4} | {regret:.4} | {ceiling:.4} | {difficulty:.2} | {train:.4} | {zoh} | {sampled} | {skipped} | {}{flag} |",
            stalled.join(", ")
        );
    }
}
