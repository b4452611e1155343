//! State estimation from a sensor's noisy, partial measurements: a continuous-discrete EKF
//! over the actual intervals between capture times, its exact covariance discretisation, and
//! the model-free prior it runs before a model is learned, and the smoother over an episode.

mod config;
mod discretise;
mod filter;
mod held;
mod prior;
mod sensor;
mod setup;
mod smoother;

pub use config::FilterConfig;
pub use discretise::van_loan;
pub use filter::{Belief, Ekf, FilterStats, Outcome, PredictionStep};
pub use held::HeldModel;
pub use prior::constant_velocity;
pub use sensor::Sensor;
pub use setup::{Estimation, SmootherModel};
pub use smoother::{smooth, Measurement};

#[cfg(test)]
mod tests;
