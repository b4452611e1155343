//! `timeless-exp swingup`: the learners on a swing-up (the pendulum, the cart-pole, the
//! acrobot), side by side on the same data budget, against the best policy of the learners' class trained on the
//! true dynamics, in process.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use rayon::prelude::*;
use timeless_core::eval::rollout::RolloutEvaluator;
use timeless_core::eval::Evaluate;
use timeless_core::learner::{train_on_true_dynamics, Learner, LearnerConfig, Method, TrainedReference};
use timeless_core::sim::environment::{Environment, EpisodeSeeds};
use timeless_core::sim::intervals::{IntervalDistribution, IntervalKind};
use timeless_core::sim::plants::{Acrobot, CartPole, FieldSimulator, Pendulum};
use timeless_core::sim::simulator::Simulator;
use timeless_node::{LearnerArgs, UsageError};
use timeless_record::{ExperimentResults, References, RunResult, RunSetup};

mod sensing;
mod stack;

/// Flags of `timeless-exp swingup`.
#[derive(Debug, Args)]
pub struct SwingupArgs {
    /// The task: `pendulum` (torque-limited, from hanging), `cartpole` (force-limited, from
    /// hanging, on a ±2.4 m track) or `acrobot` (torque at the elbow only, from hanging).
    #[arg(long, value_enum, default_value = "pendulum")]
    task: SwingupTask,
    /// Seeds per cell (each: the x0 stream, the schedule, exploration and the learner's own
    /// randomness).
    #[arg(long, default_value_t = 5)]
    seeds: usize,
    /// Episodes per run (the data budget).
    #[arg(long, default_value_t = 20)]
    episodes: usize,
    /// Interval error rates e of U[dt/e, dt·e] (dt = 20 ms).
    #[arg(long, default_value = "1,2", value_delimiter = ',')]
    errs: Vec<f64>,
    /// Methods (each with the swing-up defaults of `timeless-learner --help`, all on the same
    /// model ensemble: CT and DT-Euler as a model of ẋ, CE linearised at the goal, one-step DT
    /// fitted to the one-step change).
    #[arg(long, default_value = "ct,dt-euler,dt,ce", value_delimiter = ',', value_parser = timeless_node::named::<Method>())]
    methods: Vec<Method>,
    /// Training runs of the reference on the true dynamics (seeds 100, 101, …): its cost is the
    /// best episode of the best run.
    #[arg(long, default_value_t = 3)]
    reference_seeds: usize,
    /// Episodes of each reference run.
    #[arg(long, default_value_t = 30)]
    reference_episodes: usize,
    /// A reduced grid (2 seeds, 8 episodes, e = 2, one reference run of 12 episodes): minutes.
    #[arg(long)]
    quick: bool,
    /// Run every cell over the real processes in sim time (`timeless-launch`, one cell after
    /// the other; the learner flags given here go to the learner's table), not in process.
    #[arg(long)]
    stack: bool,
    /// Output folder (results.json, results.csv, reference.json, the figures).
    #[arg(long, default_value = "out/swingup")]
    out: PathBuf,
    /// The learner's settings (flags given here override the swing-up defaults for every method).
    #[command(flatten)]
    learner: LearnerArgs,
    /// The sensor and its estimator.
    #[command(flatten)]
    sensing: sensing::SensingArgs,
}

/// A swing-up task of core's plants.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SwingupTask {
    /// The torque-limited pendulum from hanging (core's Pendulum::swingup_task).
    Pendulum,
    /// The force-limited cart-pole from hanging (CartPole::swingup_task).
    Cartpole,
    /// The acrobot from hanging, torque at the elbow (Acrobot::swingup_task).
    Acrobot,
}

impl SwingupTask {
    /// Its simulator and evaluator (the evaluation set drawn from `seed`).
    fn simulator(self, seed: u64) -> (FieldSimulator, RolloutEvaluator) {
        let sim = match self {
            Self::Pendulum => FieldSimulator::pendulum_swingup(Pendulum::default(), seed),
            Self::Cartpole => FieldSimulator::cartpole_swingup(CartPole::default(), seed),
            Self::Acrobot => FieldSimulator::acrobot_swingup(Acrobot::default(), seed),
        };
        let judge = RolloutEvaluator::of_simulator(&sim);
        (sim, judge)
    }
}

struct Cell {
    method: Method,
    err: f64,
    seed: u64,
}

/// The learner settings of `method` at error rate `err`: the task's defaults, then the flags.
fn config_for(args: &SwingupArgs, method: Method, err: f64, seed: u64) -> Result<LearnerConfig> {
    let (sim, _) = args.task.simulator(seed);
    let intervals = IntervalDistribution::new(IntervalKind::Uniform, sim.spec().dt, err)?;
    let mut config = LearnerConfig::for_task(method, intervals, sim.spec());
    args.learner.apply(&mut config)?;
    config.seed = seed;
    config.estimation = args.sensing.estimation(args.task, sim.spec())?;
    Ok(config)
}

/// Runs the grid and writes results.json and reference.json; prints the table.
pub fn run(args: &SwingupArgs) -> Result<()> {
    let (seeds, episodes, errs) =
        if args.quick { (args.seeds.min(2), 8, vec![2.0]) } else { (args.seeds, args.episodes, args.errs.clone()) };
    let (reference_seeds, reference_episodes) =
        if args.quick { (1, 12) } else { (args.reference_seeds, args.reference_episodes) };
    for (name, value) in [("seeds", seeds), ("episodes", episodes), ("reference-seeds", reference_seeds)] {
        if value == 0 {
            return Err(UsageError::new(name, "must be at least 1").into());
        }
    }
    if let Some(bad) = errs.iter().find(|e| !(**e >= 1.0 && e.is_finite())) {
        return Err(UsageError::new("errs", format!("{bad} (each must be >= 1)")).into());
    }
    // Validate the flags once, before any work starts.
    config_for(args, Method::Ct, errs[0], 0)?;
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    // The reference: CT's policy class and policy step on the true dynamics, judged on seed 0's
    // evaluation set like every run (the evaluation set is the plant's, drawn from its seed).
    eprintln!("reference: {reference_seeds} run(s) of {reference_episodes} episodes on the true dynamics");
    let template = config_for(args, Method::Ct, 1.0, 0)?;
    let (_, judge) = args.task.simulator(0);
    let runs = (0..reference_seeds as u64)
        .into_par_iter()
        .map(|i| train_on_true_dynamics(args.task.simulator(100 + i).0, &judge, &template, 100 + i, reference_episodes))
        .collect::<timeless_core::Result<Vec<_>>>()?;
    let reference = TrainedReference::best(&runs).context("no reference run")?;
    std::fs::write(args.out.join("reference.json"), serde_json::to_string_pretty(&runs)?)?;
    eprintln!(
        "reference cost {:.4} (success {:?}, seed {}, episode {})",
        reference.cost, reference.success_rate, reference.seed, reference.episode
    );
    let mut cells = Vec::new();
    for &method in &args.methods {
        for &err in &errs {
            for seed in 0..seeds as u64 {
                cells.push(Cell { method, err, seed });
            }
        }
    }
    if args.stack {
        let mut runs = Vec::with_capacity(cells.len());
        for (i, cell) in cells.iter().enumerate() {
            eprintln!("[{}/{}] {} e={} seed {}", i + 1, cells.len(), cell.method.name(), cell.err, cell.seed);
            runs.push(
                stack::run_cell(args, cell, episodes, &reference).with_context(|| {
                    format!("{} e={} seed {} over the stack", cell.method.name(), cell.err, cell.seed)
                })?,
            );
        }
        let results = ExperimentResults { experiment: "swingup-stack".into(), runs };
        crate::results::write_all(&results, &args.out)?;
        crate::figures::draw_all(&results, &args.out)?;
        print_summary(&results, episodes);
        return Ok(());
    }
    let bar = crate::grid::bar((cells.len() * episodes) as u64, "episodes");
    let runs = cells
        .par_iter()
        .map(|cell| {
            run_one(args, cell, episodes, &reference, &bar)
                .with_context(|| format!("{} e={} seed {}", cell.method.name(), cell.err, cell.seed))
        })
        .collect::<Result<Vec<_>>>()?;
    bar.finish();
    let results = ExperimentResults { experiment: "swingup".into(), runs };
    crate::results::write_all(&results, &args.out)?;
    crate::figures::draw_all(&results, &args.out)?;
    print_summary(&results, episodes);
    Ok(())
}

fn run_one(
    args: &SwingupArgs,
    cell: &Cell,
    episodes: usize,
    reference: &TrainedReference,
    bar: &crate::grid::Progress,
) -> Result<RunResult> {
    let config = config_for(args, cell.method, cell.err, cell.seed)?;
    // Every run is judged on the same evaluation set (seed 0's) as the reference.
    let (sim, _) = args.task.simulator(cell.seed);
    let (_, judge) = args.task.simulator(0);
    let task = sim.spec().clone();
    let zero = judge.references()?.zero_cost;
    let references = References { zero_cost: zero, reference_cost: Some(reference.cost), ..References::default() };
    let setup = RunSetup {
        method: cell.method.name().into(),
        simulator: sim.name().into(),
        model: config.model.name(),
        n: task.n(),
        m: task.m(),
        dt: config.intervals.dt,
        err: cell.err,
        intervals: config.intervals.kind.to_string(),
        seed: cell.seed,
    };
    let estimation = config.estimation.clone();
    let mut learner = Learner::new(config, task)?;
    let mut env = Environment::from_simulator(Box::new(sim));
    if let Some(estimation) = estimation {
        let true_sensor = args.sensing.true_sensor(&estimation);
        env = env.with_estimation(estimation)?;
        if let Some(sensor) = true_sensor {
            env = env.with_sensor(sensor)?;
        }
    }
    if let Some(sigma) = args.sensing.raw_noise()? {
        env = env.with_observation_noise(sigma);
    }
    let mut result = RunResult::new(setup, references);
    for _ in 0..episodes {
        let mut row = learner.run_episode(&mut env, &judge, EpisodeSeeds::all(cell.seed))?;
        let evaluation = judge.evaluate(&learner.control_law());
        row.eval_cost = evaluation.cost;
        row.success_rate = evaluation.success_rate;
        result.episodes.push(row);
        bar.inc(1);
    }
    Ok(result)
}

/// The first episode (from 1) after which every evaluation start was swung up, if any.
fn first_success(run: &RunResult) -> Option<usize> {
    run.episodes.iter().position(|e| e.success_rate == Some(1.0)).map(|i| i + 1)
}

/// Per (method, e): seeds swung up within the budget and at its end, first-success episodes,
/// the final eval / reference (median), training seconds per episode (median).
pub fn print_summary(results: &ExperimentResults, episodes: usize) {
    let mut keys: Vec<(String, String, u64)> = results
        .runs
        .iter()
        .map(|r| (r.setup.method.clone(), r.setup.model.clone(), (r.setup.err * 1000.0).round() as u64))
        .collect();
    keys.sort();
    keys.dedup();
    println!("| method | model | e | swung up within {episodes} episodes (seeds) | first success, episode per seed | swung up at the end | final eval / reference (median) | per seed | train s/episode (median) |");
    println!("|---|---|---|---|---|---|---|---|---|");
    for (method, model, err) in keys {
        let runs: Vec<&RunResult> = results
            .runs
            .iter()
            .filter(|r| {
                (&r.setup.method, &r.setup.model, (r.setup.err * 1000.0).round() as u64) == (&method, &model, err)
            })
            .collect();
        let firsts: Vec<String> = runs.iter().map(|r| first_success(r).map_or("–".into(), |e| e.to_string())).collect();
        let within = runs.iter().filter(|r| first_success(r).is_some()).count();
        let at_end = runs.iter().filter(|r| r.episodes.last().and_then(|e| e.success_rate) == Some(1.0)).count();
        let finals: Vec<f64> = runs.iter().map(|r| r.final_ratio()).collect();
        let per_seed: Vec<String> = finals.iter().map(|v| format!("{v:.3}")).collect();
        println!(
            "| {method} | {model} | {} | {within} of {} | {} | {at_end} of {} | {:.3} | {} | {:.2} |",
            err as f64 / 1000.0,
            runs.len(),
            firsts.join(", "),
            runs.len(),
            crate::results::median(finals.iter().copied()),
            per_seed.join(", "),
            crate::results::median(runs.iter().map(|r| r.mean_train_seconds()))
        );
    }
}
