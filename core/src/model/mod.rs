//! Learned dynamics (Algorithm 2): affine models and their regression fit, and an affine model
//! with an MLP residual.

mod affine;
mod buffer;
mod euler;
mod mlp;
mod regression;

pub use affine::{AffineModel, DampedDynamics, DiscountedStep, Dynamics};
pub use buffer::{ReplayBuffer, Transition};
pub use euler::EulerStep;
pub use mlp::{MlpModel, MlpResidual, MlpResidualState};
pub use regression::{FitMethod, LinearRegression, Prior, RegressionState};
