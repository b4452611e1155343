//! `timeless-exp exp3`: learning through a perception pipeline with random latency, scored under
//! that latency with and without model-based compensation (in process).

use std::path::{Path, PathBuf};

use anyhow::{anyhow, Context, Result};
use clap::Args;
use rayon::prelude::*;
use timeless_core::eval::Evaluate;
use timeless_core::learner::{Learner, LearnerConfig, Method};
use timeless_core::lqr::LqrTask;
use timeless_core::sim::environment::{Environment, EpisodeSeeds};
use timeless_core::sim::intervals::IntervalDistribution;
use timeless_core::sim::latency::Pipeline;
use timeless_core::sim::latency::{DeliveryPolicy, LatencyDistribution};
use timeless_node::LearnerArgs;

use timeless_launch::{Clock, LaunchSpec};

use timeless_node::UsageError;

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
    /// Run every cell over the real processes (sim time, through `timeless-launch`) instead
    /// of in process. The plant scores each policy exactly as in process, so the cells agree.
    #[arg(long)]
    stack: bool,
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
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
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
    /// Through the pipeline, the state predicted by the true model: what compensation can buy
    /// at best (the rest is the first frame's wait and the jittered holds). In process only.
    #[serde(default)]
    compensated_true: Option<f64>,
    /// Run over the real processes.
    #[serde(default)]
    stack: bool,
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
    if seeds == 0 {
        return Err(UsageError::new("seeds", "must be >= 1").into());
    }
    if episodes == 0 {
        return Err(UsageError::new("episodes", "must be >= 1").into());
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
    let label = |c: &Cell| format!("{} ({}, {}) {} seed {}", c.3.name(), c.0, c.1, c.2.name(), c.4);
    let results = if args.stack {
        // One stack at a time: each is five processes on this machine's two cores.
        let launcher = crate::stack::launcher()?;
        let dir = args.out.join("stack");
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        let mut results = Vec::with_capacity(cells.len());
        for c in &cells {
            results.push(run_stack(c, episodes, &launcher, &dir).with_context(|| label(c))?);
            bar.inc(1);
        }
        results
    } else {
        cells
            .par_iter()
            .map(|c| {
                let out = run_one(c, episodes, &template).with_context(|| label(c));
                bar.inc(1);
                out
            })
            .collect::<Result<Vec<_>>>()?
    };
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
                    // DT's policy carries no model of ẋ: its dashed line is the true model's.
                    let values = of.filter_map(|c| {
                        let j = if compensated { c.compensated.or(c.compensated_true)? } else { c.eval_latency };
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
                line("DT, true-model compensation", "dt", true),
            ],
        ));
    }
    crate::figures::latency_figure(&panels, &names, path)
}

/// One cell of the grid: (n, m, latency, method, seed).
type Cell = (usize, usize, LatencyDistribution, Method, u64);

/// One cell in process: learn through the pipeline, then the plant's scores of the final policy.
fn run_one(cell: &Cell, episodes: usize, template: &LearnerConfig) -> Result<Exp3Cell> {
    let (n, m, latency, method, seed) = cell;
    let task = LqrTask::random(*n, *m, *seed)?;
    let optimum = timeless_core::lqr::RiccatiOptimum::solve(&task)?.cost;
    let config = LearnerConfig { method: *method, seed: *seed, ..template.clone() };
    let mut learner = Learner::new(config, task.task_spec(0.01)?)?;
    let stale = pipeline(latency.clone())?;
    let mut env = Environment::new(task.clone()).with_pipeline(stale.clone());
    for _ in 0..episodes {
        learner.run_episode(&mut env, &task, EpisodeSeeds::all(*seed))?;
    }
    let law = learner.control_law();
    // The controller compensates with the model of ẋ a policy carries (what `wire::policy_msg`
    // sends); DT's one-step model is not one, so a DT policy is sent without it.
    let model = method.fits_derivative().then(|| learner.model());
    let score = task.under_latency(&law, &stale, model.as_ref()).context("the LQR plant scores under latency")?;
    let exact = timeless_core::model::AffineModel::new(task.a.clone(), task.b.clone());
    let bound = task.under_latency(&law, &stale, Some(&exact)).and_then(|s| s.compensated);
    Ok(Exp3Cell {
        method: method.name().into(),
        n: *n,
        m: *m,
        latency_dist: latency.name(),
        seed: *seed,
        optimum,
        eval_cost: learner.evaluate(&task),
        no_latency: score.no_latency.context("the LQR plant scores with zero latency")?,
        eval_latency: score.cost,
        eval_latency_se: score.std_error,
        compensated: score.compensated,
        compensated_true: bound,
        stack: false,
    })
}

/// One cell over the real processes: the same seeds as in process, the plant's scores of the
/// final policy from results.json.
fn run_stack(cell: &Cell, episodes: usize, launcher: &Path, dir: &Path) -> Result<Exp3Cell> {
    let (n, m, latency, method, seed) = cell;
    let name =
        format!("{}-n{n}-m{m}-{}-s{seed}", method.name(), latency.name()).replace([':', ','], "_").replace('.', "p");
    let file = dir.join(format!("{name}.toml"));
    let s = *seed as i64;
    LaunchSpec::new(&name, Clock::Sim)
        .with_viz(false)
        .dt(0.01)
        .set("plant", "n", *n as i64)
        .set("plant", "m", *m as i64)
        .set("plant", "seed", s)
        .set("perception", "latency_dist", latency.name().as_str())
        .set("perception", "capture_rate", 100.0)
        .set("perception", "seed", s)
        .set("controller", "seed", s)
        .set("learner", "method", method.name())
        .set("learner", "episodes", episodes as i64)
        .set("learner", "seed", s)
        .write(&file)?;
    let ns = format!("exp3-{}-{name}", std::process::id());
    let run = crate::stack::launch_one(launcher, &file, &ns, dir, &name)?;
    let last = run.episodes.last().ok_or_else(|| anyhow!("{name}: no episodes"))?;
    let score = last.latency.ok_or_else(|| anyhow!("{name}: the plant published no score under latency"))?;
    Ok(Exp3Cell {
        method: method.name().into(),
        n: *n,
        m: *m,
        latency_dist: latency.name(),
        seed: *seed,
        optimum: run.references.optimum.ok_or_else(|| anyhow!("{name}: no J*"))?,
        eval_cost: last.eval_cost,
        no_latency: score.no_latency.ok_or_else(|| anyhow!("{name}: the plant published no zero-latency score"))?,
        eval_latency: score.cost,
        eval_latency_se: score.std_error,
        compensated: score.compensated,
        compensated_true: None,
        stack: true,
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
