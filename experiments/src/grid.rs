//! The experiment grids and their parallel execution.

use std::collections::HashMap;

use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use timeless_core::estimate::{Estimation, FilterConfig, Sensor, SmootherModel};
use timeless_core::eval::SampledIntervalsCost;
use timeless_core::learner::{Learner, LearnerConfig, Method};
use timeless_core::lqr::{sampled_data_cost, LqrTask};
use timeless_core::sim::environment::{Environment, EpisodeSeeds};
use timeless_core::sim::intervals::{IntervalDistribution, IntervalKind};
use timeless_record::{ExperimentResults, References, RunResult, RunSetup};

/// Which of the paper's experiments.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Experiment {
    /// Consistent intervals, varying dt.
    Exp1,
    /// Inconsistent intervals, varying e and task size.
    Exp2,
}

impl Experiment {
    /// "exp1" or "exp2".
    pub fn name(self) -> &'static str {
        match self {
            Self::Exp1 => "exp1",
            Self::Exp2 => "exp2",
        }
    }
}

/// What to run: the grid is fixed by the experiment, these choose its extent.
#[derive(Debug, Clone)]
pub struct GridSpec {
    /// The experiment.
    pub experiment: Experiment,
    /// Task seeds.
    pub seeds: Vec<u64>,
    /// Episodes per run.
    pub episodes: usize,
    /// Learners.
    pub methods: Vec<Method>,
    /// Interval family of the inconsistent settings (exp2).
    pub intervals: IntervalKind,
    /// Learner settings; method, intervals and seed are replaced per run.
    pub learner: LearnerConfig,
    /// Measurement noise on every observed state.
    pub obs_noise: f64,
    /// With noise: estimate the state (the prior's random-walk intensity) instead of acting on
    /// and fitting the raw measurements.
    pub estimator: Option<f64>,
}

/// One cell of the grid.
#[derive(Debug, Clone, Copy)]
pub struct RunSpec {
    /// The learner.
    pub method: Method,
    /// State dimension.
    pub n: usize,
    /// Control dimension.
    pub m: usize,
    /// Control intervals.
    pub intervals: IntervalDistribution,
    /// Task seed.
    pub seed: u64,
}

impl GridSpec {
    fn settings(&self) -> Vec<(usize, usize, IntervalDistribution)> {
        let valid = |kind, dt, err| IntervalDistribution::new(kind, dt, err).expect("grid values are valid");
        match self.experiment {
            Experiment::Exp1 => {
                [0.01, 0.05, 0.1, 0.5].iter().map(|&dt| (8, 8, valid(IntervalKind::Uniform, dt, 1.0))).collect()
            }
            Experiment::Exp2 => {
                let intervals: Vec<IntervalDistribution> = match self.intervals {
                    IntervalKind::Uniform => {
                        [1.0, 1.5, 2.0].iter().map(|&e| valid(IntervalKind::Uniform, 0.01, e)).collect()
                    }
                    IntervalKind::Exponential => {
                        vec![valid(IntervalKind::Uniform, 0.01, 1.0), valid(IntervalKind::Exponential, 0.01, 1.0)]
                    }
                    IntervalKind::Normal => vec![
                        valid(IntervalKind::Uniform, 0.01, 1.0),
                        IntervalDistribution::normal(0.01, 0.25).expect("valid"),
                    ],
                };
                [(8, 8), (64, 8)].iter().flat_map(|&(n, m)| intervals.iter().map(move |&iv| (n, m, iv))).collect()
            }
        }
    }

    /// Every cell of the grid, largest tasks first.
    pub fn runs(&self) -> Vec<RunSpec> {
        let mut runs = Vec::new();
        for (n, m, intervals) in self.settings() {
            for &method in &self.methods {
                for &seed in &self.seeds {
                    runs.push(RunSpec { method, n, m, intervals, seed });
                }
            }
        }
        // Largest first, so the slow (64, 8) runs do not trail at the end.
        runs.sort_by_key(|r| std::cmp::Reverse(r.n));
        runs
    }
}

pub(crate) fn bar(len: u64, what: &str) -> Progress {
    let bar = ProgressBar::new(len);
    bar.set_style(
        ProgressStyle::with_template("{msg:>12} [{elapsed_precise}] {wide_bar} {pos}/{len} (eta {eta})")
            .expect("static template")
            .progress_chars("=> "),
    );
    bar.set_message(what.to_string());
    let plain = !std::io::IsTerminal::is_terminal(&std::io::stderr());
    Progress { bar, plain, what: what.to_string(), every: (len / 20).max(1) }
}

/// Progress of long work: a bar on a terminal, else a line every 5 % (a log, CI).
pub(crate) struct Progress {
    bar: ProgressBar,
    plain: bool,
    what: String,
    every: u64,
}

impl Progress {
    /// One more done.
    pub(crate) fn inc(&self, k: u64) {
        self.bar.inc(k);
        let (pos, len) = (self.bar.position(), self.bar.length().unwrap_or(0));
        if self.plain && (pos % self.every == 0 || pos == len) {
            eprintln!("{}: {pos}/{len} after {:.0} s", self.what, self.bar.elapsed().as_secs_f64());
        }
    }

    /// All done.
    pub(crate) fn finish(&self) {
        self.bar.finish();
    }
}

/// Runs every cell of the grid (in parallel) and collects the results.
pub fn run(spec: &GridSpec) -> Result<ExperimentResults> {
    let runs = spec.runs();
    let mut tasks: Vec<(usize, usize, u64)> = runs.iter().map(|r| (r.n, r.m, r.seed)).collect();
    tasks.sort();
    tasks.dedup();
    let refs_bar = bar(tasks.len() as u64, "references");
    let references: HashMap<(usize, usize, u64), (LqrTask, References)> = tasks
        .par_iter()
        .map(|&(n, m, seed)| {
            let task = LqrTask::random(n, m, seed)?;
            let refs = timeless_node::reference_cache::references(&task)
                .with_context(|| format!("task ({n}, {m}) seed {seed}"))?;
            refs_bar.inc(1);
            Ok(((n, m, seed), (task, refs)))
        })
        .collect::<Result<_>>()?;
    refs_bar.finish();
    let episodes_bar = bar((runs.len() * spec.episodes) as u64, "episodes");
    let results = runs
        .par_iter()
        .map(|run| {
            let (task, refs) = &references[&(run.n, run.m, run.seed)];
            run_one(run, &spec.learner, task, refs, (spec.episodes, spec.obs_noise, spec.estimator), &episodes_bar)
        })
        .collect::<Result<Vec<_>>>()?;
    episodes_bar.finish();
    Ok(ExperimentResults { experiment: spec.experiment.name().into(), runs: results })
}

pub(crate) fn run_one(
    run: &RunSpec,
    template: &LearnerConfig,
    task: &LqrTask,
    refs: &References,
    (episodes, obs_noise, estimator): (usize, f64, Option<f64>),
    bar: &Progress,
) -> Result<RunResult> {
    let estimation = match estimator {
        Some(q) => Some(Estimation {
            sensor: Sensor::full(run.n, obs_noise)?,
            config: FilterConfig::new(run.n, q),
            prior_noise: vec![q; run.n],
            rates: Vec::new(),
            smoother: SmootherModel::Prior,
            adaptive_noise: false,
        }),
        None => None,
    };
    let config = LearnerConfig {
        method: run.method,
        intervals: run.intervals,
        seed: run.seed,
        estimation: estimation.clone(),
        ..template.clone()
    };
    let mut learner = Learner::new(config, task.task_spec(run.intervals.dt)?)?;
    let mut env = Environment::new(task.clone()).with_observation_noise(obs_noise);
    if let Some(estimation) = estimation {
        env = env.with_estimation(estimation)?;
    }
    let setup = RunSetup {
        method: run.method.name().into(),
        simulator: "lqr".into(),
        model: template.model.name(),
        n: run.n,
        m: run.m,
        dt: run.intervals.dt,
        err: run.intervals.err,
        intervals: run.intervals.kind.to_string(),
        seed: run.seed,
    };
    let mut result = RunResult::new(setup, *refs);
    result.obs_noise = (obs_noise > 0.0).then_some(obs_noise);
    result.derivatives = (template.derivatives != timeless_core::learner::Derivatives::Exact)
        .then(|| template.derivatives.name().to_string());
    // The final policy is also scored acting through a ZOH at the run's own intervals.
    let sampled = SampledIntervalsCost::new(task, &run.intervals, 64, 256, run.seed)?;
    for episode in 0..episodes {
        let mut row = learner
            .run_episode(&mut env, task, EpisodeSeeds::all(run.seed))
            .with_context(|| format!("{} on ({}, {}) seed {}", run.method.name(), run.n, run.m, run.seed))?;
        let consistent = run.intervals.kind == IntervalKind::Uniform && run.intervals.err == 1.0;
        let zoh_eval_cost = match learner.policy().as_affine() {
            Some((k, k0)) if consistent && run.method != Method::Ce && k0.iter().all(|v| *v == 0.0) => {
                Some(sampled_data_cost(task, &k, run.intervals.dt)?)
            }
            _ => None,
        };
        let eval_sampled = match learner.policy().as_affine() {
            Some((k, k0)) if episode + 1 == episodes && run.method != Method::Ce && k0.iter().all(|v| *v == 0.0) => {
                Some(sampled.cost(&k))
            }
            _ => None,
        };
        row.zoh_eval_cost = zoh_eval_cost;
        row.eval_sampled = eval_sampled.map(|e| e.mean);
        row.eval_sampled_se = eval_sampled.map(|e| e.std_error);
        result.episodes.push(row);
        bar.inc(1);
    }
    Ok(result)
}
