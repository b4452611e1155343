//! Plants other than the LQR task: their true dynamics, simulators and evaluators.

mod cartpole;
mod linearise;
mod rollout;

pub use cartpole::{CartPole, CartPoleSimulator};
pub use linearise::{infinite_horizon_gain, linearise};
pub use rollout::{RolloutEvaluator, EVAL_GRID};

/// The true dynamics ẋ = f(x, u) of a plant.
pub trait VectorField: Send + Sync + std::fmt::Debug {
    /// State dimension n.
    fn n(&self) -> usize;
    /// Control dimension m.
    fn m(&self) -> usize;
    /// Writes f(x, u) into `xdot`.
    fn f(&self, x: &[f64], u: &[f64], xdot: &mut [f64]);
}
