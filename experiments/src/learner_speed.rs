//! `timeless-exp learner-speed`: the stack's learner against the same learner in process, in
//! pairs run one after the other (this machine's speed drifts between minutes, so only a pair
//! compares). Same task, seeds and settings: the two see the same data and do the same solver
//! work (the table shows both counts), so the ratio of their rates is the stack's own cost.

use std::path::PathBuf;

use anyhow::{bail, Result};
use clap::Args;
use timeless_core::learner::{LearnerConfig, Method};
use timeless_core::sim::intervals::{IntervalDistribution, IntervalKind};
use timeless_record::{RunResult, TrainPhases};

/// Flags of `timeless-exp learner-speed`.
#[derive(Debug, Args)]
pub struct LearnerSpeedArgs {
    /// State dimension of the task (m = 8, e = 2, uniform intervals, dt = 0.01, CT).
    #[arg(long, default_value_t = 64)]
    n: usize,
    /// Episodes of each run.
    #[arg(long, default_value_t = 30)]
    episodes: u64,
    /// Pairs (in process, then the stack) to run.
    #[arg(long, default_value_t = 3)]
    pairs: usize,
    /// Task seed (also every node's and the learner's seed).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output folder: results.json (every run), the launch files, logs and run folders.
    #[arg(long, default_value = "out/learner-speed")]
    out: PathBuf,
}

/// The (n, 8) task's learner in process (its own environment, the stack learner's settings).
pub(crate) fn in_process((n, seed): (usize, u64), episodes: u64) -> Result<RunResult> {
    let task = timeless_core::lqr::LqrTask::random(n, 8, seed)?;
    let refs = timeless_node::reference_cache::references(&task)?;
    let intervals = IntervalDistribution::new(IntervalKind::Uniform, 0.01, 2.0)?;
    let template = LearnerConfig::for_task(Method::Ct, intervals, &task.task_spec(0.01)?);
    let run = crate::grid::RunSpec { method: Method::Ct, n, m: 8, intervals, seed };
    let bar = crate::grid::bar(episodes, &format!("in process n = {n}"));
    let result = crate::grid::run_one(&run, &template, &task, &refs, (usize::try_from(episodes)?, 0.0, None), &bar)?;
    bar.finish();
    Ok(result)
}

/// A run's training time by phase.
pub(crate) struct Phases {
    each: Vec<TrainPhases>,
    /// Solver steps (accepted and rejected) of the policy phase.
    solver_steps: usize,
}

impl Phases {
    /// The header of [`Phases::columns`].
    pub(crate) const HEADER: &'static str =
        "updates   prepare ms     fit ms  policy ms selection ms      steps     step/s  solver steps  µs/solver step";

    /// The phases a run recorded.
    pub(crate) fn of(run: &RunResult) -> Self {
        let each = run.episodes.iter().filter_map(|e| e.phases).collect();
        let tallies = run.episodes.iter().filter_map(|e| e.policy_steps);
        Self { each, solver_steps: tallies.map(|t| t.solver_accepted + t.solver_rejected).sum() }
    }

    fn median_ms(&self, phase: fn(&TrainPhases) -> f64) -> f64 {
        let mut v: Vec<f64> = self.each.iter().map(phase).collect();
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).map_or(f64::NAN, |s| s * 1e3)
    }

    fn steps(&self) -> u64 {
        self.each.iter().map(|p| p.policy_steps).sum()
    }

    fn policy_seconds(&self) -> f64 {
        self.each.iter().map(|p| p.policy).sum()
    }

    /// Policy gradient steps per second of the policy phase.
    pub(crate) fn rate(&self) -> f64 {
        self.steps() as f64 / self.policy_seconds()
    }

    /// Each phase's median per update, the steps, their rate and the solver's work.
    pub(crate) fn columns(&self) -> String {
        format!(
            "{:>7} {:>12.2} {:>10.2} {:>10.2} {:>12.2} {:>10} {:>10.1} {:>13} {:>15.1}",
            self.each.len(),
            self.median_ms(|p| p.prepare),
            self.median_ms(|p| p.fit),
            self.median_ms(|p| p.policy),
            self.median_ms(|p| p.selection),
            self.steps(),
            self.rate(),
            self.solver_steps,
            self.policy_seconds() / self.solver_steps as f64 * 1e6,
        )
    }
}

/// Runs the pairs and prints the table.
pub fn run(args: &LearnerSpeedArgs) -> Result<()> {
    for (field, value) in [("n", args.n as u64), ("episodes", args.episodes), ("pairs", args.pairs as u64)] {
        if value == 0 {
            bail!(timeless_node::UsageError::new(field, "at least 1"));
        }
    }
    std::fs::create_dir_all(&args.out)?;
    let mut lines = vec![format!("{:>4} {:<10} {} {:>13}", "pair", "learner", Phases::HEADER, "stack / in")];
    let (mut ratios, mut runs) = (Vec::new(), Vec::new());
    for pair in 0..args.pairs {
        let inside = in_process((args.n, args.seed), args.episodes)?;
        let name = format!("stack-n{}-{pair}", args.n);
        let (stack, _) = crate::stack::launch_task(&args.out, &name, (args.n, args.seed), None, args.episodes, |s| s)?;
        let (a, b) = (Phases::of(&inside), Phases::of(&stack));
        let ratio = b.rate() / a.rate();
        lines.push(format!("{pair:>4} {:<10} {} {:>13}", "in process", a.columns(), ""));
        lines.push(format!("{pair:>4} {:<10} {} {ratio:>13.3}", "stack", b.columns()));
        eprintln!("[learner-speed] pair {pair}: stack / in process {ratio:.3}");
        ratios.push(ratio);
        runs.extend([inside, stack]);
    }
    ratios.sort_by(f64::total_cmp);
    let median = ratios[ratios.len() / 2];
    let results = crate::results::ExperimentResults { experiment: "learner-speed".into(), runs };
    std::fs::write(args.out.join("results.json"), serde_json::to_vec_pretty(&results)?)?;
    let table = lines.join("\n");
    std::fs::write(args.out.join("table.txt"), format!("{table}\nmedian stack / in process: {median:.3}\n"))?;
    println!("{table}");
    println!("median stack / in process (policy steps per second): {median:.3} (the goal: ≥ 0.9)");
    println!(
        "({n}, 8) CT, e = 2, {e} episodes a run, the stack in sim time with the launch files' learner (nice 10). Each phase's median per update: prepare (the episode into transitions, buffered), the model fit, the policy's gradient steps, the selection; step/s: Σ steps / Σ policy seconds; µs/solver step: policy seconds over the solver's accepted and rejected steps.",
        n = args.n,
        e = args.episodes
    );
    Ok(())
}
