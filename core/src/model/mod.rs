//! Learned dynamics (Algorithm 2): affine models and their regression fit (on ẋ labels, or by
//! matching the exact flow between timestamped states), an affine model with an MLP residual, and
//! an ensemble of those (neural ODEs on the angles' sine and cosine).

mod affine;
mod buffer;
mod ensemble;
mod ensemble_mean;
mod euler;
mod feature_ridge;
mod flow_fit;
mod held_flow;
mod linearise;
mod mlp;
mod regression;

pub use affine::{AffineModel, DampedDynamics, DiscountedStep, Dynamics};
pub use buffer::{ReplayBuffer, Transition};
pub use ensemble::{predictions_of, Ensemble, EnsembleFit};
pub use ensemble_mean::EnsembleMean;
pub use euler::EulerStep;
pub use feature_ridge::ridge_on_features;
pub use flow_fit::{FlowFit, FlowFitReport};
pub use held_flow::{HeldFlow, HeldFlowStats};
pub use linearise::{jacobians, mean_jacobians};
pub use mlp::{MlpFit, MlpModel, MlpResidual, MlpResidualState};
pub use regression::{FitMethod, LinearRegression, Prior, RegressionState};
