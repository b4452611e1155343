//! One exp2 cell learning from timestamped states alone (`--derivatives none`), with the
//! trajectory-matching fit's report after every episode: what docs/design.md quotes.
//!
//! cargo run --release -p timeless-exp --example flow_fit_trace -- [SEED] [N] [E] [EPISODES] [ct|dt-euler|ce] [OBS_NOISE]
//! (defaults: 2 64 2 10 ct 0; m = 8, dt = 0.01, uniform intervals U[dt/E, dt·E]).

use anyhow::{Context, Result};
use timeless_core::learner::{Derivatives, Learner, LearnerConfig, Method};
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
    let (seed, n, e, episodes) =
        (arg(&args, 1, 2u64)?, arg(&args, 2, 64usize)?, arg(&args, 3, 2.0f64)?, arg(&args, 4, 10usize)?);
    let method = match args.get(5).map(String::as_str) {
        None | Some("ct") => Method::Ct,
        Some("dt-euler") => Method::DtEuler,
        Some("ce") => Method::Ce,
        Some(other) => anyhow::bail!("method {other:?}: expected ct, dt-euler or ce"),
    };
    let task = LqrTask::random(n, 8, seed)?;
    let intervals = IntervalDistribution::new(IntervalKind::Uniform, 0.01, e)?;
    let mut config = LearnerConfig::new(method, intervals);
    config.seed = seed;
    config.derivatives = Derivatives::StatesOnly;
    let mut learner = Learner::new(config, task.task_spec(0.01)?)?;
    let mut env = Environment::new(task.clone()).with_observation_noise(arg(&args, 6, 0.0f64)?);
    let norm = |a: &nalgebra::DMatrix<f64>| a.column_iter().map(|c| c.lp_norm(1)).fold(0.0, f64::max);
    println!("true ‖A‖₁ {:.3}", norm(&task.a));
    for _ in 0..episodes {
        let out = learner.run_episode(&mut env, &task, EpisodeSeeds::all(seed))?;
        let model = learner.model();
        let error = (model.wx() - &task.a).norm() / task.a.norm();
        println!(
            "episode {} eval {:.4} train {:.2} s penalty {:?} fit {:?} ‖Â‖₁ {:.3} ‖Â − A‖/‖A‖ {:.2e}",
            out.episode,
            out.eval_cost,
            out.train_seconds,
            out.ridge_lambda,
            learner.flow_fit(),
            norm(&model.wx()),
            error
        );
    }
    Ok(())
}
