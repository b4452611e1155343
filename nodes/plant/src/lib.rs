//! The plant node: simulates a [`Plant`] between command arrivals, answers `plant/spec`,
//! `plant/reset` and (sim time) `plant/sample`, publishes `plant/state` (and `clock`), and
//! evaluates every published policy on the true dynamics (`eval`).

mod plant;
mod sim;

pub use plant::{evaluate_on, LqrPlant, Plant, References, ReferencesHandle};
pub use sim::{run, PlantConfig};
