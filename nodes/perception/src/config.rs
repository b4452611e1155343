//! Flags of the perception node.

use clap::Args;
use timeless_core::intervals::{IntervalDistribution, IntervalKind};
use timeless_node::{CommonArgs, UsageError};

/// Flags of the perception node.
#[derive(Debug, Clone, Args)]
pub struct PerceptionConfig {
    /// Connection, namespace and clock.
    #[command(flatten)]
    pub common: CommonArgs,
    /// Interval distribution: uniform (U[dt/e, dt·e]), exponential (mean dt), normal (N(dt, (jitter·dt)²)).
    #[arg(long, value_enum, default_value = "uniform")]
    pub intervals: IntervalKind,
    /// Error rate e ≥ 1 of the uniform distribution (1 = consistent).
    #[arg(long, default_value_t = 1.0)]
    pub err: f64,
    /// Relative standard deviation of the normal distribution.
    #[arg(long, default_value_t = 0.25)]
    pub jitter: f64,
    /// Age of each delivered sample in seconds (in wall clock the transport adds its own).
    #[arg(long, default_value_t = 0.0)]
    pub latency: f64,
    /// Probability that a sample is dropped instead of delivered.
    #[arg(long, default_value_t = 0.0)]
    pub drop: f64,
    /// Seed of the schedule and the drops (episode e draws from the named stream (seed, e)).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

impl PerceptionConfig {
    /// The interval distribution around the plant's nominal `dt`, every value checked (naming
    /// the first bad one).
    pub fn intervals(&self, dt: f64) -> anyhow::Result<IntervalDistribution> {
        if !(self.latency.is_finite() && self.latency >= 0.0) {
            return Err(UsageError::new("latency", format!("{} (must be >= 0)", self.latency)).into());
        }
        if !(0.0..1.0).contains(&self.drop) {
            return Err(UsageError::new("drop", format!("{} (must be in [0, 1))", self.drop)).into());
        }
        Ok(match self.intervals {
            IntervalKind::Normal => IntervalDistribution::normal(dt, self.jitter)?,
            kind => IntervalDistribution::new(kind, dt, self.err)?,
        })
    }
}
