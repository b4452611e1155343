//! `timeless-exp exp3`: learning through a perception pipeline with random latency, scored under
//! that latency with and without model-based compensation (in process).

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use rayon::prelude::*;
use timeless_core::environment::{Environment, EpisodeSeeds};
use timeless_core::intervals::IntervalDistribution;
use timeless_core::latency::{DeliveryPolicy, LatencyDistribution};
use timeless_core::latency_cost::{cost_under_latency, Pipeline};
use timeless_core::learner::{Learner, LearnerArgs, LearnerConfig, Method};
use timeless_core::lqr::LqrTask;

use crate::cli::UsageError;

/// Flags of `timeless-exp exp3`.
#[derive(Debug, Args)]
pub struct Exp3Args {
    /// Task seeds.
    #[arg(long, default_value_t = 5)]
    seeds: usize,
    /// Episodes per run.
    #[arg(long, default_value_t = 30)]
    episodes: usize,
    /// 2 seeds, 10 episodes.
    #[arg(long)]
    quick: bool,
    /// Latency distributions (capture at 100 Hz, FIFO), `;`-separated.
    #[arg(
        long,
        default_value = "const:0.005;uniform:0,0.01;lognormal:0.005,0.5;lognormal:0.005,1.0",
        value_delimiter = ';'
    )]
    latencies: Vec<String>,
    /// Rollouts per score under latency.
    #[arg(long, default_value_t = 64)]
    rollouts: usize,
    /// Output folder (exp3.json, fig_exp3_latency.png).
    #[arg(long, default_value = "out/exp3")]
    out: PathBuf,
    /// Redraw the table and figure of an earlier run's exp3.json (into its folder) instead of running.
    #[arg(long)]
    from: Option<PathBuf>,
    /// The learner's settings.
    #[command(flatten)]
    learner: LearnerArgs,
}

/// One cell's scores of the final policy.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Exp3Cell {
    method: String,
    n: usize,
    m: usize,
    latency_dist: String,
    seed: u64,
    /// J*.
    optimum: f64,
    /// Applied continuously, no latency.
    eval_cost: f64,
    /// Through the same 100 Hz capture with zero latency.
    no_latency: f64,
    /// Through the pipeline, acting on the stale state.
    eval_latency: f64,
    eval_latency_se: f64,
    /// Through the pipeline, the state predicted by the learner's model (CT only).
    compensated: Option<f64>,
    compensated_se: Option<f64>,
    /// Through the pipeline, the state predicted by the true model: what compensation can buy
    /// at best (the rest is the first frame's wait and the jittered holds).
    #[serde(default)]
    compensated_true: Option<f64>,
}

fn pipeline(latency: LatencyDistribution) -> Result<Pipeline> {
    Ok(Pipeline { capture: IntervalDistribution::consistent(0.01)?, latency, delivery: DeliveryPolicy::Fifo })
}

/// Runs the grid, prints the table and writes exp3.json.
pub fn run(args: &Exp3Args) -> Result<()> {
    if let Some(path) = &args.from {
        let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let cells: Vec<Exp3Cell> =
            serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
        let mut names: Vec<String> = Vec::new();
        for c in &cells {
            if !names.contains(&c.latency_dist) {
                names.push(c.latency_dist.clone());
            }
        }
        let latencies: Vec<LatencyDistribution> =
            names.iter().map(|n| LatencyDistribution::parse(n)).collect::<Result<_, _>>()?;
        print_table(&cells, &latencies);
        let dir = path.parent().unwrap_or(std::path::Path::new("."));
        return draw(&cells, &latencies, &dir.join("fig_exp3_latency.png"));
    }
    let (seeds, episodes) =
        if args.quick { (args.seeds.min(2), args.episodes.min(10)) } else { (args.seeds, args.episodes) };
    if seeds == 0 || episodes == 0 || args.rollouts < 2 {
        return Err(UsageError::new("seeds", "seeds, episodes >= 1 and rollouts >= 2").into());
    }
    let latencies: Vec<LatencyDistribution> = args
        .latencies
        .iter()
        .map(|l| LatencyDistribution::parse(l).map_err(|e| UsageError::new("latencies", e.to_string())))
        .collect::<Result<_, _>>()?;
    let mut template = LearnerConfig::new(Method::Ct, IntervalDistribution::consistent(0.01)?);
    args.learner.apply(&mut template)?;
    let mut cells = Vec::new();
    for (n, m) in [(8, 8), (64, 8)] {
        for latency in &latencies {
            for method in [Method::Ct, Method::Dt] {
                for seed in 0..seeds as u64 {
                    cells.push((n, m, latency.clone(), method, seed));
                }
            }
        }
    }
    cells.sort_by_key(|c| std::cmp::Reverse(c.0));
    let bar = crate::grid::bar(cells.len() as u64, "runs");
    let results = cells
        .par_iter()
        .map(|(n, m, latency, method, seed)| {
            let out = run_one(*n, *m, latency, *method, *seed, episodes, args.rollouts, &template)
                .with_context(|| format!("{} ({n}, {m}) {} seed {seed}", method.name(), latency.name()));
            bar.inc(1);
            out
        })
        .collect::<Result<Vec<_>>>()?;
    bar.finish();
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    std::fs::write(args.out.join("exp3.json"), serde_json::to_string_pretty(&results)?)?;
    print_table(&results, &latencies);
    draw(&results, &latencies, &args.out.join("fig_exp3_latency.png"))
}

/// The figure: median loss against zero latency per distribution, per size, method, compensation.
fn draw(cells: &[Exp3Cell], latencies: &[LatencyDistribution], path: &std::path::Path) -> Result<()> {
    let names: Vec<String> = latencies.iter().map(LatencyDistribution::name).collect();
    let mut panels = Vec::new();
    for (n, m) in [(8, 8), (64, 8)] {
        let loss = |method: &str, compensated: bool| -> Vec<f64> {
            names
                .iter()
                .map(|l| {
                    let of =
                        cells.iter().filter(|c| (c.n, c.m) == (n, m) && &c.latency_dist == l && c.method == method);
                    let values = of.filter_map(|c| {
                        let j = if compensated { c.compensated? } else { c.eval_latency };
                        Some(100.0 * (j / c.no_latency - 1.0))
                    });
                    crate::results::median(values)
                })
                .collect()
        };
        let line = |label: &str, method: &str, dashed: bool| crate::figures::LossLine {
            label: label.into(),
            method: method.into(),
            dashed,
            losses: loss(method, dashed),
        };
        panels.push((
            format!("({n}, {m})"),
            vec![
                line("CT, no compensation", "ct", false),
                line("CT, model compensation", "ct", true),
                line("DT, no compensation", "dt", false),
            ],
        ));
    }
    crate::figures::latency_figure(&panels, &names, path)
}

#[allow(clippy::too_many_arguments)]
fn run_one(
    n: usize,
    m: usize,
    latency: &LatencyDistribution,
    method: Method,
    seed: u64,
    episodes: usize,
    rollouts: usize,
    template: &LearnerConfig,
) -> Result<Exp3Cell> {
    let task = LqrTask::random(n, m, seed)?;
    let optimum = timeless_core::lqr::RiccatiOptimum::solve(&task)?.cost;
    let config = LearnerConfig { method, seed, ..template.clone() };
    let mut learner = Learner::new(config, task.task_spec(0.01)?)?;
    let mut env = Environment::new(task.clone()).with_pipeline(pipeline(latency.clone())?);
    for _ in 0..episodes {
        learner.run_episode(&mut env, EpisodeSeeds::all(seed))?;
    }
    let law = learner.control_law();
    let stale = pipeline(latency.clone())?;
    let score = 0xe3 ^ seed;
    let no_latency =
        cost_under_latency(&task, &law, &pipeline(LatencyDistribution::Const(0.0))?, None, rollouts, score)?;
    let late = cost_under_latency(&task, &law, &stale, None, rollouts, score)?;
    // Compensation integrates a model of ẋ: CT's. DT's one-step model is not one.
    let compensated = match method {
        Method::Ct => Some(cost_under_latency(&task, &law, &stale, Some(&learner.model()), rollouts, score)?),
        _ => None,
    };
    let exact = timeless_core::model::AffineModel::new(task.a.clone(), task.b.clone());
    let bound = cost_under_latency(&task, &law, &stale, Some(&exact), rollouts, score)?;
    Ok(Exp3Cell {
        method: method.name().into(),
        n,
        m,
        latency_dist: latency.name(),
        seed,
        optimum,
        eval_cost: learner.evaluate(&env)?,
        no_latency: no_latency.mean,
        eval_latency: late.mean,
        eval_latency_se: late.std_error,
        compensated: compensated.map(|c| c.mean),
        compensated_se: compensated.map(|c| c.std_error),
        compensated_true: Some(bound.mean),
    })
}

fn print_table(cells: &[Exp3Cell], latencies: &[LatencyDistribution]) {
    println!("| (n, m) | latency | method | eval/J* (continuous) | no latency /J* | latency: loss vs no latency | compensated: loss vs no latency | true-model compensation: loss |");
    println!("|---|---|---|---|---|---|---|---|");
    for (n, m) in [(8, 8), (64, 8)] {
        for l in latencies {
            for method in ["ct", "dt"] {
                let of: Vec<&Exp3Cell> = cells
                    .iter()
                    .filter(|c| (c.n, c.m) == (n, m) && c.latency_dist == l.name() && c.method == method)
                    .collect();
                if of.is_empty() {
                    continue;
                }
                let med = |f: &dyn Fn(&Exp3Cell) -> f64| crate::results::median(of.iter().map(|c| f(c)));
                let loss = med(&|c| c.eval_latency / c.no_latency - 1.0);
                let comp = of
                    .iter()
                    .all(|c| c.compensated.is_some())
                    .then(|| med(&|c| c.compensated.unwrap() / c.no_latency - 1.0));
                let bound = of
                    .iter()
                    .all(|c| c.compensated_true.is_some())
                    .then(|| med(&|c| c.compensated_true.unwrap() / c.no_latency - 1.0));
                let percent = |v: Option<f64>| v.map_or("–".into(), |v| format!("{:+.2} %", 100.0 * v));
                println!(
                    "| ({n}, {m}) | {} | {method} | {:.4} | {:.4} | {:+.2} % | {} | {} |",
                    l.name(),
                    med(&|c| c.eval_cost / c.optimum),
                    med(&|c| c.no_latency / c.optimum),
                    100.0 * loss,
                    percent(comp),
                    percent(bound)
                );
            }
        }
    }
}
