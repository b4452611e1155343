//! Plants other than the LQR task: their true dynamics and simulators (their evaluators are
//! in `eval::rollout`).

mod acrobot;
mod cartpole;
mod field_dynamics;
mod field_simulator;
mod linearise;
mod pendulum;

pub use acrobot::Acrobot;
pub use cartpole::CartPole;
pub use field_dynamics::FieldDynamics;
pub use field_simulator::FieldSimulator;
pub use linearise::{infinite_horizon_gain, linearise};
pub use pendulum::Pendulum;

/// The true dynamics ẋ = f(x, u) of a plant.
pub trait VectorField: Send + Sync + std::fmt::Debug {
    /// State dimension n.
    fn n(&self) -> usize;
    /// Control dimension m.
    fn m(&self) -> usize;
    /// Writes f(x, u) into `xdot`.
    fn f(&self, x: &[f64], u: &[f64], xdot: &mut [f64]);
}
