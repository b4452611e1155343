//! State estimation from a sensor's noisy, partial measurements: a continuous-discrete EKF
//! over the actual intervals between capture times, its exact covariance discretisation, and
//! the model-free prior it runs before a model is learned.

mod config;
mod discretise;
mod filter;
mod held;
mod prior;

pub use config::FilterConfig;
pub use discretise::van_loan;
pub use filter::{Belief, Ekf, FilterStats, Outcome};
pub use held::HeldModel;
pub use prior::constant_velocity;

#[cfg(test)]
mod tests;
