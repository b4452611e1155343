//! The reference of a task no linear gain solves (a swing-up): the best policy of the learner's
//! own class trained through the same policy step on the plant's true dynamics — the same
//! adjoint, the same starts (its own rollouts' visited states) — best of several seeds. A
//! learner's cost over it says what the learned model costs, not what the policy class does.

use std::sync::Arc;

use super::{Learner, LearnerConfig};
use crate::error::Result;
use crate::eval::rollout::RolloutEvaluator;
use crate::eval::Evaluate;
use crate::sim::environment::{Environment, EpisodeSeeds};
use crate::sim::plants::{FieldDynamics, FieldSimulator};
use crate::sim::simulator::Simulator;

/// The best evaluation one training run on the true dynamics reached.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TrainedReference {
    /// Its true cost (the judge's).
    pub cost: f64,
    /// Its success rate, where the task has a criterion.
    pub success_rate: Option<f64>,
    /// The training run's seed.
    pub seed: u64,
    /// The episode (from 0) after which it was reached.
    pub episode: usize,
}

impl TrainedReference {
    /// The best (lowest cost) of several runs.
    pub fn best(runs: &[TrainedReference]) -> Option<TrainedReference> {
        runs.iter().copied().min_by(|a, b| a.cost.total_cmp(&b.cost))
    }
}

/// `config`'s learner planning with the true dynamics of `sim` for `episodes` episodes (seed
/// `seed` for everything), each policy judged by `judge`; its best episode.
pub fn train_on_true_dynamics(
    sim: FieldSimulator,
    judge: &RolloutEvaluator,
    config: &LearnerConfig,
    seed: u64,
    episodes: usize,
) -> Result<TrainedReference> {
    let task = sim.spec().clone();
    let dynamics = Arc::new(FieldDynamics::new(sim.plant()));
    let mut learner = Learner::with_known_dynamics(LearnerConfig { seed, ..config.clone() }, task, dynamics)?;
    let mut env = Environment::from_simulator(Box::new(sim));
    let mut best = TrainedReference { cost: f64::INFINITY, success_rate: None, seed, episode: 0 };
    for episode in 0..episodes {
        learner.run_episode(&mut env, judge, EpisodeSeeds::all(seed))?;
        let evaluation = judge.evaluate(&learner.control_law());
        if evaluation.cost < best.cost {
            best = TrainedReference { cost: evaluation.cost, success_rate: evaluation.success_rate, seed, episode };
        }
    }
    Ok(best)
}
