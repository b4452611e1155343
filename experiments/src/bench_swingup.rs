//! `timeless-exp bench --swingup`: the swing-up's policy learning with a neural ODE ensemble —
//! one gradient step and one episode's training (the members' fit and the policy steps), timed
//! through the learner itself on the pendulum's data.

use std::time::Instant;

use anyhow::Result;
use timeless_core::eval::rollout::RolloutEvaluator;
use timeless_core::learner::{Learner, LearnerConfig, Method, ModelKind};
use timeless_core::sim::environment::{Environment, EpisodeSeeds};
use timeless_core::sim::intervals::{IntervalDistribution, IntervalKind};
use timeless_core::sim::plants::{FieldSimulator, Pendulum};
use timeless_core::sim::simulator::Simulator;

use crate::results::median;

/// A swing-up learner with `steps` policy steps per episode (the swing-up default without) and
/// an ensemble of `members` × `hidden`, after `warm` episodes of data.
fn warmed_learner(members: usize, hidden: usize, steps: Option<usize>, warm: usize) -> Result<Learner> {
    let sim = FieldSimulator::pendulum_swingup(Pendulum::default(), 0);
    let judge = RolloutEvaluator::of_simulator(&sim);
    let intervals = IntervalDistribution::new(IntervalKind::Uniform, sim.spec().dt, 2.0)?;
    let mut config = LearnerConfig::for_task(Method::Ct, intervals, sim.spec());
    config.model = ModelKind::Ensemble { members, hidden };
    config.policy_steps = steps.unwrap_or(config.policy_steps);
    let mut learner = Learner::new(config, sim.spec().clone())?;
    let mut env = Environment::from_simulator(Box::new(sim));
    for _ in 0..warm {
        learner.run_episode(&mut env, &judge, EpisodeSeeds::all(0))?;
    }
    Ok(learner)
}

/// The median seconds of `reps` calls of `train` (each one episode's fit and policy steps).
fn train_seconds(learner: &mut Learner, reps: usize) -> Result<f64> {
    let times = (0..reps)
        .map(|_| {
            let start = Instant::now();
            learner.train()?;
            Ok(start.elapsed().as_secs_f64())
        })
        .collect::<Result<Vec<f64>>>()?;
    Ok(median(times.into_iter()))
}

/// Prints the table: per ensemble, a gradient step (batch 8) and an episode's training.
pub fn table(reps: usize) -> Result<()> {
    let warm = 3;
    let steps = {
        let sim = FieldSimulator::pendulum_swingup(Pendulum::default(), 0);
        let intervals = IntervalDistribution::new(IntervalKind::Uniform, sim.spec().dt, 2.0)?;
        LearnerConfig::for_task(Method::Ct, intervals, sim.spec()).policy_steps
    };
    println!("## The pendulum swing-up's policy learning (batch 8, mlp-bounded:32 policy, Dopri5 rtol 1e-4, adjoint), after {warm} episodes of data, median of {reps}\n");
    println!(
        "| model | members × hidden | fit (ms) | one gradient step (ms) | an episode's training: fit + {steps} steps + selection (s) |"
    );
    println!("|---|---|---|---|---|");
    for (members, hidden) in [(1, 32), (5, 32), (5, 64)] {
        // The fit alone is the training with one policy step (and the selection's two
        // predictions); a step is what the others add to it.
        let fit = train_seconds(&mut warmed_learner(members, hidden, Some(1), warm)?, reps)?;
        let episode = train_seconds(&mut warmed_learner(members, hidden, None, warm)?, reps)?;
        let step = (episode - fit) / (steps - 1) as f64;
        println!(
            "| {} | {members} × {hidden} | {:.0} | {:.2} | {:.2} |",
            ModelKind::Ensemble { members, hidden }.name(),
            fit * 1e3,
            step * 1e3,
            episode
        );
    }
    println!();
    Ok(())
}
