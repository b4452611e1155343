//! `timeless-exp plants`: the learners on the nonlinear cart-pole, against the LQR gain of its
//! true linearisation (the reference cost), in process.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use rayon::prelude::*;
use timeless_core::eval::rollout::RolloutEvaluator;
use timeless_core::eval::Evaluate;
use timeless_core::learner::{Learner, LearnerConfig, Method, ModelKind};
use timeless_core::sim::environment::{Environment, EpisodeSeeds};
use timeless_core::sim::intervals::IntervalDistribution;
use timeless_core::sim::plants::{CartPole, FieldSimulator};
use timeless_core::sim::simulator::Simulator;
use timeless_node::LearnerArgs;
use timeless_record::{ExperimentResults, RunResult, RunSetup};

use timeless_launch::{Clock, LaunchSpec};

use timeless_node::UsageError;

/// Flags of `timeless-exp plants`.
#[derive(Debug, Args)]
pub struct PlantsArgs {
    /// Seeds (each: the x0 stream, the schedule, exploration and the learner's own randomness).
    #[arg(long, default_value_t = 3)]
    seeds: usize,
    /// Episodes per run.
    #[arg(long, default_value_t = 30)]
    episodes: usize,
    /// Interval error rate e of U[dt/e, dt·e] (dt = the cart-pole's 20 ms).
    #[arg(long, default_value_t = 2.0)]
    err: f64,
    /// Methods.
    #[arg(long, default_value = "ct,dt,ce", value_delimiter = ',', value_parser = timeless_node::named::<Method>())]
    methods: Vec<Method>,
    /// CT's dynamics models to compare (`affine`, `mlp:H`); DT and CE always fit affine models.
    #[arg(long, default_value = "affine,mlp:32", value_delimiter = ',')]
    models: Vec<String>,
    /// Output folder (results.json, results.csv).
    #[arg(long, default_value = "out/plants")]
    out: PathBuf,
    /// Run every cell over the real processes (sim time, through timeless-launch) instead of in
    /// process.
    #[arg(long)]
    stack: bool,
    /// With --stack: the plant command to run instead of `timeless-plant --simulator cartpole`
    /// (e.g. `.venv/bin/timeless-plant-mujoco`).
    #[arg(long, requires = "stack")]
    plant_command: Option<String>,
    /// The learner's settings.
    #[command(flatten)]
    learner: LearnerArgs,
}

struct Cell {
    method: Method,
    model: ModelKind,
    seed: u64,
}

/// Runs the grid and writes results.json (the summary names eval / reference per cell).
pub fn run(args: &PlantsArgs) -> Result<()> {
    if args.seeds == 0 || args.episodes == 0 {
        return Err(UsageError::new(if args.seeds == 0 { "seeds" } else { "episodes" }, "must be at least 1").into());
    }
    let intervals = IntervalDistribution::new(timeless_core::sim::intervals::IntervalKind::Uniform, 0.02, args.err)?;
    let models: Vec<ModelKind> = args
        .models
        .iter()
        .map(|m| m.parse())
        .collect::<Result<_, _>>()
        .map_err(|e: timeless_core::CoreError| UsageError::new("models", e.to_string()))?;
    let mut template = LearnerConfig::new(Method::Ct, intervals);
    args.learner.apply(&mut template)?;
    let mut cells = Vec::new();
    for &method in &args.methods {
        let kinds: Vec<ModelKind> = if method == Method::Ct { models.clone() } else { vec![ModelKind::Affine] };
        for model in kinds {
            for seed in 0..args.seeds as u64 {
                cells.push(Cell { method, model, seed });
            }
        }
    }
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    if args.stack {
        let runs = cells
            .iter()
            .enumerate()
            .map(|(i, cell)| {
                eprintln!(
                    "[{}/{}] {} {} seed {}",
                    i + 1,
                    cells.len(),
                    cell.method.name(),
                    cell.model.name(),
                    cell.seed
                );
                over_the_stack(args, cell)
            })
            .collect::<Result<Vec<_>>>()?;
        let results = ExperimentResults { experiment: "plants-stack".into(), runs };
        crate::results::write_all(&results, &args.out)?;
        crate::figures::draw_all(&results, &args.out)?;
        print_summary(&results);
        return Ok(());
    }
    let bar = crate::grid::bar((cells.len() * args.episodes) as u64, "episodes");
    let runs = cells
        .par_iter()
        .map(|cell| {
            let config = LearnerConfig { method: cell.method, model: cell.model, seed: cell.seed, ..template.clone() };
            run_one(config, cell.seed, args.episodes, &bar)
                .with_context(|| format!("{} {} seed {}", cell.method.name(), cell.model.name(), cell.seed))
        })
        .collect::<Result<Vec<_>>>()?;
    bar.finish();
    let results = ExperimentResults { experiment: "plants".into(), runs };
    crate::results::write_all(&results, &args.out)?;
    crate::figures::draw_all(&results, &args.out)?;
    print_summary(&results);
    Ok(())
}

/// One cell as a sim-time stack: the same seeds for every node, the plant swapped by its table.
fn over_the_stack(args: &PlantsArgs, cell: &Cell) -> Result<RunResult> {
    let seed = cell.seed as i64;
    let name = format!("{}-{}-s{}", cell.method.name(), cell.model.name().replace(':', ""), cell.seed);
    let dir = args.out.join("stack");
    std::fs::create_dir_all(&dir)?;
    let mut spec = LaunchSpec::new(&name, Clock::Sim).with_viz(false);
    spec = match &args.plant_command {
        Some(command) => spec.set("plant", "command", command.as_str()),
        None => spec.set("plant", "simulator", "cartpole"),
    };
    let file = dir.join(format!("{name}.toml"));
    spec.set("plant", "seed", seed)
        .set("perception", "err", args.err)
        .set("perception", "seed", seed)
        .set("controller", "seed", seed)
        .set("learner", "method", cell.method.name())
        .set("learner", "model", cell.model.name().as_str())
        .set("learner", "episodes", args.episodes as i64)
        .set("learner", "seed", seed)
        .write(&file)?;
    let ns = format!("plants-{}-{name}", std::process::id());
    crate::stack::launch_one(&crate::stack::launcher()?, &file, &ns, &dir, &name)
}

fn run_one(config: LearnerConfig, seed: u64, episodes: usize, bar: &crate::grid::Progress) -> Result<RunResult> {
    let sim = FieldSimulator::cartpole(CartPole::default(), seed);
    let task = sim.spec().clone();
    let judge = RolloutEvaluator::of_simulator(&sim);
    let mut env = Environment::from_simulator(Box::new(sim));
    let refs = judge.references()?;
    let (method, model, intervals) = (config.method, config.model, config.intervals);
    let mut learner = Learner::new(config, task)?;
    let setup = RunSetup {
        method: method.name().into(),
        simulator: "cartpole".into(),
        model: model.name(),
        n: 4,
        m: 1,
        dt: intervals.dt,
        err: intervals.err,
        intervals: intervals.kind.to_string(),
        seed,
    };
    let mut result = RunResult::new(setup, refs);
    for _ in 0..episodes {
        let mut row = learner.run_episode(&mut env, &judge, EpisodeSeeds::all(seed))?;
        let evaluation = judge.evaluate(&learner.control_law());
        row.eval_cost = evaluation.cost;
        row.max_deviation = evaluation.max_deviation;
        row.success_rate = evaluation.success_rate;
        result.episodes.push(row);
        bar.inc(1);
    }
    Ok(result)
}

/// Per (method, model): the median over seeds of the final eval / reference, and whether the
/// pole stayed within ±0.2 rad for every x0 of the evaluation set.
pub fn print_summary(results: &ExperimentResults) {
    let mut keys: Vec<(String, String, String)> = results
        .runs
        .iter()
        .map(|r| (r.setup.simulator.clone(), r.setup.method.clone(), r.setup.model.clone()))
        .collect();
    keys.sort();
    keys.dedup();
    println!("| plant | method | model | final eval / reference (median) | per seed | best episode (median) | max pole angle (rad, worst seed) | train s/episode (median) |");
    println!("|---|---|---|---|---|---|---|---|");
    for (plant, method, model) in keys {
        let runs: Vec<&RunResult> = results
            .runs
            .iter()
            .filter(|r| (&r.setup.simulator, &r.setup.method, &r.setup.model) == (&plant, &method, &model))
            .collect();
        let finals: Vec<f64> = runs.iter().map(|r| r.final_ratio()).collect();
        let best: Vec<f64> = runs
            .iter()
            .map(|r| r.episodes.iter().map(|e| e.eval_cost / r.reference()).fold(f64::INFINITY, f64::min))
            .collect();
        let angle = runs
            .iter()
            .filter_map(|r| r.episodes.last().and_then(|e| e.max_deviation.as_ref()).map(|d| d[1]))
            .fold(0.0f64, f64::max);
        let per_seed: Vec<String> = finals.iter().map(|v| format!("{v:.3}")).collect();
        println!(
            "| {plant} | {method} | {model} | {:.3} | {} | {:.3} | {angle:.3} | {:.3} |",
            crate::results::median(finals.iter().copied()),
            per_seed.join(", "),
            crate::results::median(best.iter().copied()),
            crate::results::median(runs.iter().map(|r| r.mean_train_seconds()))
        );
    }
}
