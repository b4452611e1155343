//! Learned dynamics (Algorithm 2): affine models and their regression fit.

mod affine;
mod buffer;
mod regression;

pub use affine::{AffineModel, Dynamics};
pub use buffer::{ReplayBuffer, Transition};
pub use regression::{FitMethod, LinearRegression, Prior, RegressionState};
