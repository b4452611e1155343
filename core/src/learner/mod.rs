//! The agents of Algorithm 1: continuous-time (Alg. 3), discrete-time baseline, certainty equivalence.
//!
//! All three share data collection, the replay buffer, model fitting and the optimiser; only
//! the policy-learning step differs (Section 4.1.2).

mod config;
mod episode;
mod estimation;
mod fitted;
#[allow(clippy::module_inception)]
mod learner;
mod method_state;
mod policy_step;
mod reference;
mod selection;
mod snapshot;
mod train;
mod transitions;

pub use config::{Derivatives, DtHorizon, FleetSteps, GradientMethod, LearnerConfig, Method, ModelKind, PolicyKind};
pub use estimation::smooth_samples;
pub use learner::{Learner, CE_KNOTS};
pub use policy_step::{PolicyStep, StartStates, StepBudget, StepTally, RISE_FACTOR};
pub use reference::{train_on_true_dynamics, TrainedReference};
pub use selection::{PolicySelection, SELECTION_STARTS};
pub use snapshot::{LearnerSnapshot, RngState};
pub use transitions::{one_step_changes, transitions, transitions_with};
