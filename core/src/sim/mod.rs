//! Simulation: the task a plant declares, the plants themselves, and how an episode is run on
//! them (intervals, perception's schedule and latency, the seeded streams, the environment).
//! Uses the math; knows nothing of evaluation or learning.

pub mod environment;
pub mod intervals;
pub mod latency;
pub mod plants;
pub mod schedule;
pub mod seeds;
pub mod simulator;
pub mod task;
