//! Evaluation: the true cost of a policy on a plant (exact for the LQR task, by rollouts for
//! the others), through a perception pipeline, and at sampled intervals; the references a
//! result is normalised by. Uses the math and the simulation; knows nothing of learning.

mod evaluator;
pub mod expected;
pub mod latency_cost;
pub mod rollout;
mod sampled;

pub use evaluator::{Evaluate, Evaluation};
pub use sampled::SampledIntervalsCost;
pub use timeless_record::{LatencyScore, References};
