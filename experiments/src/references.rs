//! `timeless-exp tasks`: each seed's task difficulty and static ceiling, from the references
//! its evaluator gives.

use anyhow::{Context, Result};
use timeless_core::eval::Evaluate;
use timeless_core::lqr::LqrTask;

/// `timeless-exp tasks`: difficulty and static ceiling of each seed's task.
pub fn print_tasks(n: usize, m: usize, seeds: usize) -> Result<()> {
    println!("| seed | J(0) | J* | J_static | J(0)/J* | J_static/J* |");
    println!("|---|---|---|---|---|---|");
    for seed in 0..seeds as u64 {
        let task = LqrTask::random(n, m, seed)?;
        let r = task.references().with_context(|| format!("task ({n}, {m}) seed {seed}"))?;
        let (zero, optimum, st) =
            (r.zero_cost.unwrap_or(f64::NAN), r.optimum.unwrap_or(f64::NAN), r.static_optimum.unwrap_or(f64::NAN));
        println!("| {seed} | {zero:.3} | {optimum:.3} | {st:.3} | {:.2} | {:.4} |", zero / optimum, st / optimum);
    }
    Ok(())
}
