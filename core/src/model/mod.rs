//! Learned dynamics (Algorithm 2): affine models and their regression fit (on ẋ labels, or by
//! matching the exact flow between timestamped states), and an affine model with an MLP residual.

mod affine;
mod buffer;
mod euler;
mod flow_fit;
mod held_flow;
mod mlp;
mod regression;

pub use affine::{AffineModel, DampedDynamics, DiscountedStep, Dynamics};
pub use buffer::{ReplayBuffer, Transition};
pub use euler::EulerStep;
pub use flow_fit::{FlowFit, FlowFitReport};
pub use held_flow::{HeldFlow, HeldFlowStats};
pub use mlp::{MlpModel, MlpResidual, MlpResidualState};
pub use regression::{FitMethod, LinearRegression, Prior, RegressionState};
