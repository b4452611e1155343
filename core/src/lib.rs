//! timeless-core: the pure math of continuous-time model-based RL.
//!
//! No I/O, no async. LQR tasks and their exact optima ([`lqr`]), an adaptive Dormand–Prince
//! solver ([`ode`]), gradients through the solve ([`gradient`]), learned models ([`model`]),
//! policies ([`policy`]), state estimation from sensors ([`estimate`]) and the learners of
//! Algorithm 1 ([`learner`]).

pub mod activation;
pub mod alloc;
pub mod angles;
pub mod cost;
pub mod error;
pub mod estimate;
pub mod eval;
pub mod gradient;
pub mod kernels;
pub mod learner;
pub mod lqr;
pub mod model;
pub mod names;
pub mod ode;
pub mod optim;
pub mod policy;
pub mod sim;
pub mod stats;

pub use error::{CoreError, Result};
