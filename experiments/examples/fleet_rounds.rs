//! A fleet of robots feeding one learner, in process: eval/J* after each update for a fleet
//! of 1 and of N on one exp2 cell (the learner of `LearnerConfig::for_fleet`, as the stack's
//! fleet runs it), with the seconds the updates took.
//!
//! cargo run --release -p timeless-exp --example fleet_rounds -- [SEED] [N] [E] [EPISODES] [ROBOTS] [FLEET_STEPS]
//! (defaults: 0 8 2 30 4 per-robot; m = 8, dt = 0.01, uniform intervals U[dt/E, dt·E], CT).

use anyhow::{Context, Result};
use timeless_core::eval::Evaluate;
use timeless_core::learner::{FleetSteps, Learner, LearnerConfig, Method};
use timeless_core::lqr::LqrTask;
use timeless_core::sim::environment::{Environment, EpisodeSeeds};
use timeless_core::sim::intervals::{IntervalDistribution, IntervalKind};

fn arg<T: std::str::FromStr>(args: &[String], i: usize, default: T) -> Result<T> {
    match args.get(i) {
        None => Ok(default),
        Some(s) => s.parse().ok().with_context(|| format!("argument {i} ({s:?}) does not parse")),
    }
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let (seed, n, e, episodes, robots) = (
        arg(&args, 1, 0u64)?,
        arg(&args, 2, 8usize)?,
        arg(&args, 3, 2.0f64)?,
        arg(&args, 4, 30usize)?,
        arg(&args, 5, 4u64)?,
    );
    let steps = match args.get(6).map(String::as_str) {
        None | Some("per-robot") => FleetSteps::PerRobot,
        Some("per-update") => FleetSteps::PerUpdate,
        Some(other) => anyhow::bail!("argument 6 ({other:?}): per-robot or per-update"),
    };
    let task = LqrTask::random(n, 8, seed)?;
    let intervals = IntervalDistribution::new(IntervalKind::Uniform, 0.01, e)?;
    let mut env = Environment::new(task.clone());
    let optimum = task.references()?.optimum.context("LQR has J*")?;
    for fleet in [1, robots] {
        let mut config =
            LearnerConfig { fleet_steps: steps, ..LearnerConfig::new(Method::Ct, intervals) }.for_fleet(fleet);
        config.seed = seed;
        let mut learner = Learner::new(config, task.task_spec(0.01)?)?;
        let mut line = format!("robots {fleet}:");
        let mut seconds = 0.0;
        for _ in 0..episodes {
            let out = learner.run_fleet_episode(&mut env, &task, EpisodeSeeds::all(seed), fleet)?;
            seconds += out.train_seconds;
            line += &format!(" {:.5}", out.eval_cost / optimum);
        }
        println!("{line}\n  train seconds {seconds:.2} over {episodes} updates");
    }
    Ok(())
}
