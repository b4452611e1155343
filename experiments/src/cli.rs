//! Command-line interface: flags, validation (exit 2 naming the field), dispatch.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand};
use timeless_core::learner::{LearnerConfig, Method};
use timeless_core::sim::intervals::IntervalKind;

use crate::grid::{Experiment, GridSpec};

use timeless_node::UsageError;

/// The paper's experiments (Figures 1–3) and the benchmark table.
#[derive(Debug, Parser)]
#[command(name = "timeless-exp", version, about)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Experiment 1: (8, 8), consistent intervals, dt ∈ {0.01, 0.05, 0.1, 0.5} (Figures 1 and 2).
    Exp1(ExpArgs),
    /// Experiment 2: inconsistent intervals e ∈ {1, 1.5, 2} at dt = 0.01, (8, 8) and (64, 8) (Figure 3).
    Exp2(ExpArgs),
    /// Benchmark table: one gradient step, one episode of policy learning, adjoint memory.
    Bench(crate::bench::BenchArgs),
    /// Print each task's difficulty J(0)/J* and static-gain ceiling J_static/J*.
    Tasks(TasksArgs),
    /// Experiment 3: learning through a perception pipeline with random latency, scored under it, with and without model-based compensation (in process).
    Exp3(crate::exp3::Exp3Args),
    /// The learners on the nonlinear cart-pole against the LQR gain of its linearisation.
    Plants(crate::plants::PlantsArgs),
    /// The learners on the pendulum swing-up (CT, DT-Euler, one-step DT, CE; e ∈ {1, 2}) against the best policy of their class trained on the true dynamics, in process.
    Swingup(crate::swingup::SwingupArgs),
    /// The fleet's throughput over the real stack: one robot, then a fleet on the same task; when the fleet reaches the single robot's final eval/J*, in wall seconds.
    Fleet(crate::fleet::FleetArgs),
    /// The stack's learner against the same learner in process (same task, seeds, data), in pairs run back to back: where each update's time goes and the ratio of their policy steps per second.
    LearnerSpeed(crate::learner_speed::LearnerSpeedArgs),
    /// Redraw the figures and print the summary table of an existing results.json.
    Plot(PlotArgs),
    /// Regenerate every committed figure and table under docs/figures by the command that wrote it (`--quick`: a reduced form of each, minutes in all).
    Reproduce(crate::reproduce::ReproduceArgs),
}

/// Flags of `plot`.
#[derive(Debug, Args)]
pub struct PlotArgs {
    /// The results.json to read.
    results: PathBuf,
    /// Where to write the figures (default: next to the results file).
    #[arg(long)]
    out: Option<PathBuf>,
}

/// Flags shared by both experiments.
#[derive(Debug, Args)]
pub struct ExpArgs {
    /// Number of task seeds (tasks S … S+N−1).
    #[arg(long, default_value_t = 5)]
    seeds: usize,
    /// First task seed S.
    #[arg(long, default_value_t = 0)]
    seed_base: u64,
    /// Standard deviation σ of Gaussian measurement noise on every observed state (the learner's
    /// samples and what the controller acts on; ẋ labels stay exact), as perception's --obs-noise.
    #[arg(long, default_value_t = 0.0)]
    obs_noise: f64,
    /// With --obs-noise: the controller acts on a state estimator's estimate and the learner
    /// fits on each episode smoothed (model-free random-walk prior of this intensity per
    /// coordinate, units²/s), not on the raw measurements.
    #[arg(long)]
    estimator: Option<f64>,
    /// Episodes per run (default 30; 10 with --quick).
    #[arg(long)]
    episodes: Option<usize>,
    /// A reduced run (2 seeds, 10 episodes) that finishes in about two minutes.
    #[arg(long)]
    quick: bool,
    /// Methods to run, comma separated: ct (continuous time), dt (discrete-time baseline, one-step
    /// model; also dt-onestep), dt-euler (CT's model, discrete policy step), ce (certainty equivalence).
    #[arg(long, default_value = "ct,dt,dt-euler,ce", value_delimiter = ',', value_parser = timeless_node::named::<Method>())]
    methods: Vec<Method>,
    /// Interval distribution for the inconsistent runs: uniform U[dt/e, dt·e], exponential (mean dt)
    /// or normal (N(dt, (0.25·dt)²)).
    #[arg(long, default_value = "uniform", value_parser = timeless_node::named::<IntervalKind>())]
    intervals: IntervalKind,
    /// Output folder for results.json, results.csv and the figures.
    #[arg(long, default_value = "out")]
    out: PathBuf,
    /// exp2 only: run every cell over the real processes (sim-time stacks via timeless-launch).
    #[arg(long)]
    stack: bool,
    /// Also write the learning curves as a Rerun recording (the same cost entities as a stack
    /// run), through `timeless-viz from-results`.
    #[arg(long)]
    rrd: Option<PathBuf>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    #[command(flatten)]
    learner: timeless_node::LearnerArgs,
}

/// Flags of `tasks`.
#[derive(Debug, Args)]
pub struct TasksArgs {
    /// State dimension n.
    #[arg(long, default_value_t = 8)]
    n: usize,
    /// Control dimension m.
    #[arg(long, default_value_t = 8)]
    m: usize,
    /// Number of seeds.
    #[arg(long, default_value_t = 5)]
    seeds: usize,
}

impl ExpArgs {
    fn spec(&self, experiment: Experiment) -> Result<GridSpec> {
        if self.seeds == 0 {
            return Err(UsageError::new("seeds", "must be at least 1").into());
        }
        let methods = self.methods.clone();
        if methods.is_empty() {
            return Err(UsageError::new("methods", "name at least one method").into());
        }
        let intervals = self.intervals;
        let episodes = self.episodes.unwrap_or(if self.quick { 10 } else { 30 });
        if episodes == 0 {
            return Err(UsageError::new("episodes", "must be at least 1").into());
        }
        let seeds = if self.quick { self.seeds.min(2) } else { self.seeds };
        // Validate the learner flags once, before any work starts.
        let mut probe =
            LearnerConfig::new(Method::Ct, timeless_core::sim::intervals::IntervalDistribution::consistent(0.01)?);
        self.learner.apply(&mut probe)?;
        if !(self.obs_noise.is_finite() && self.obs_noise >= 0.0) {
            return Err(UsageError::new("obs-noise", format!("{} (must be >= 0)", self.obs_noise)).into());
        }
        if let Some(q) = self.estimator.filter(|q| !(q.is_finite() && *q > 0.0)) {
            return Err(UsageError::new("estimator", format!("{q} (must be > 0)")).into());
        }
        if self.estimator.is_some() && self.obs_noise == 0.0 {
            return Err(UsageError::new("estimator", "needs --obs-noise > 0").into());
        }
        Ok(GridSpec {
            obs_noise: self.obs_noise,
            estimator: self.estimator,
            experiment,
            seeds: (self.seed_base..self.seed_base + seeds as u64).collect(),
            episodes,
            methods,
            intervals,
            learner: probe,
        })
    }
}

/// Runs the parsed command.
pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Exp1(args) => run_experiment(&args, Experiment::Exp1),
        Command::Exp2(args) => run_experiment(&args, Experiment::Exp2),
        Command::Bench(args) => crate::bench::run(&args),
        Command::Plants(args) => crate::plants::run(&args),
        Command::Swingup(args) => crate::swingup::run(&args),
        Command::Exp3(args) => crate::exp3::run(&args),
        Command::Fleet(args) => crate::fleet::run(&args),
        Command::LearnerSpeed(args) => crate::learner_speed::run(&args),
        Command::Reproduce(args) => crate::reproduce::run(&args),
        Command::Tasks(args) => crate::references::print_tasks(args.n, args.m, args.seeds),
        Command::Plot(args) => {
            let results = crate::results::read(&args.results)?;
            let out = args.out.clone().unwrap_or_else(|| args.results.parent().unwrap_or(Path::new(".")).to_path_buf());
            std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
            crate::figures::draw_all(&results, &out)?;
            if results.experiment.starts_with("plants") {
                crate::plants::print_summary(&results);
            } else if results.experiment == "swingup" {
                let episodes = results.runs.iter().map(|r| r.episodes.len()).max().unwrap_or(0);
                crate::swingup::print_summary(&results, episodes);
            } else {
                crate::results::print_summary(&results);
            }
            Ok(())
        }
    }
}

/// Runs `timeless-viz from-results` (viz is the only crate that depends on rerun).
fn write_rrd(results: &Path, rrd: &Path) -> Result<()> {
    let viz =
        std::env::current_exe()?.parent().map(|d| d.join("timeless-viz")).filter(|p| p.exists()).ok_or_else(|| {
            UsageError::new("rrd", "timeless-viz is not built next to timeless-exp (cargo build --release --workspace)")
        })?;
    let status = std::process::Command::new(viz)
        .arg("from-results")
        .arg(results)
        .arg(format!("--rerun=save={}", rrd.display()))
        .status()
        .context("running timeless-viz")?;
    if !status.success() {
        anyhow::bail!("timeless-viz from-results failed ({status})");
    }
    Ok(())
}

fn run_experiment(args: &ExpArgs, experiment: Experiment) -> Result<()> {
    let spec = args.spec(experiment)?;
    if let Some(threads) = args.threads {
        if threads == 0 {
            return Err(UsageError::new("threads", "must be at least 1").into());
        }
        rayon::ThreadPoolBuilder::new().num_threads(threads).build_global().context("starting the thread pool")?;
    }
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating output folder {}", args.out.display()))?;
    let results = if args.stack {
        if experiment != Experiment::Exp2 {
            return Err(UsageError::new("stack", "only exp2 runs over the stack").into());
        }
        crate::stack::run(&spec, &args.out)?
    } else {
        crate::grid::run(&spec)?
    };
    crate::results::write_all(&results, &args.out)?;
    crate::figures::draw_all(&results, &args.out)?;
    crate::results::print_summary(&results);
    eprintln!("wrote {}/results.json, results.csv and figures", args.out.display());
    if let Some(rrd) = &args.rrd {
        write_rrd(&args.out.join("results.json"), rrd)?;
        eprintln!("wrote {}", rrd.display());
    }
    Ok(())
}
