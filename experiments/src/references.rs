//! Per-task references: the Riccati optimum, the best static gain, the cost of doing nothing.

use anyhow::{Context, Result};
use timeless_core::lqr::{LqrTask, RiccatiOptimum, StaticOptimum};

/// What every result is normalised by.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TaskReferences {
    /// J*.
    pub optimum: f64,
    /// The best static linear gain's cost.
    pub static_optimum: f64,
    /// J(u = 0).
    pub zero_cost: f64,
}

impl TaskReferences {
    /// Computes the references of `task` (the static optimum takes ~20 s for (64, 8)).
    pub fn compute(task: &LqrTask) -> Result<Self> {
        let riccati = RiccatiOptimum::solve(task).context("solving the Riccati equation")?;
        let static_gain = StaticOptimum::solve(task, &riccati).context("finding the best static gain")?;
        Ok(Self { optimum: riccati.cost, static_optimum: static_gain.cost, zero_cost: task.zero_cost() })
    }
}

/// `timeless-exp tasks`: difficulty and static ceiling of each seed's task.
pub fn print_tasks(n: usize, m: usize, seeds: usize) -> Result<()> {
    println!("| seed | J(0) | J* | J_static | J(0)/J* | J_static/J* |");
    println!("|---|---|---|---|---|---|");
    for seed in 0..seeds as u64 {
        let task = LqrTask::random(n, m, seed)?;
        let r = TaskReferences::compute(&task)?;
        println!(
            "| {seed} | {:.3} | {:.3} | {:.3} | {:.2} | {:.4} |",
            r.zero_cost,
            r.optimum,
            r.static_optimum,
            r.zero_cost / r.optimum,
            r.static_optimum / r.optimum
        );
    }
    Ok(())
}
