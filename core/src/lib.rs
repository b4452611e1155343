//! timeless-core: the pure math of continuous-time model-based RL.
//!
//! No I/O, no async. LQR tasks and their exact optima ([`lqr`]), an adaptive Dormand–Prince
//! solver ([`ode`]), gradients through the solve ([`gradient`]), learned models ([`model`]),
//! policies ([`policy`]) and the learners of Algorithm 1 ([`learner`]).

pub mod environment;
pub mod error;
pub mod evaluate;
pub mod gradient;
pub mod intervals;
pub mod kernels;
pub mod latency;
pub mod latency_cost;
pub mod learner;
pub mod lqr;
pub mod model;
pub mod names;
pub mod ode;
pub mod optim;
pub mod plants;
pub mod policy;
pub mod schedule;
pub mod seeds;
pub mod simulator;
pub mod stats;
pub mod task;

pub use error::{CoreError, Result};
