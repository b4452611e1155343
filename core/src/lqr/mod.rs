//! Linear-quadratic regulator tasks: the true environment, its exact costs and optima.

mod cost;
mod riccati;
mod static_gain;
mod task;
mod zoh;

pub(crate) use cost::gramian_integral;
pub use cost::{affine_policy_cost, linear_policy_cost, sampled_data_cost};
pub use riccati::{time_varying_gain_cost, CertaintyEquivalentGain, RiccatiOptimum};
pub use static_gain::{Stage, StaticOptimum, ONE_STAGE, STAGES};
pub use task::LqrTask;
pub use zoh::ZohStep;
