//! Flags of the perception node.

use clap::Args;
use timeless_core::sim::intervals::{IntervalDistribution, IntervalKind};
use timeless_core::sim::latency::{DeliveryPolicy, LatencyDistribution};
use timeless_node::{CommonArgs, UsageError};

/// Flags of the perception node.
#[derive(Debug, Clone, Args)]
pub struct PerceptionConfig {
    /// Connection, namespace and clock.
    #[command(flatten)]
    pub common: CommonArgs,
    /// Interval distribution: uniform (U[dt/e, dt·e]), exponential (mean dt), normal (N(dt, (jitter·dt)²)).
    #[arg(long, default_value = "uniform", value_parser = timeless_node::named::<IntervalKind>())]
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
    /// A perception pipeline instead: frames captured at --capture-rate, each processed for a
    /// random time: `const:L`, `uniform:a,b`, `lognormal:median,sigma`, `exponential:mean` or
    /// `empirical:FILE` (a CSV of measured latencies, one per line, resampled), all in seconds.
    #[arg(long)]
    pub latency_dist: Option<String>,
    /// With --latency-dist: frames per second (default 1/dt, the plant's nominal interval).
    /// --intervals and --err still shape the capture intervals around 1/rate.
    #[arg(long)]
    pub capture_rate: Option<f64>,
    /// With --latency-dist: `fifo` delivers every frame in capture order; `freshest` drops a
    /// frame still processing when a newer one is ready first (counted, logged at shutdown).
    #[arg(long, default_value = "fifo", value_parser = timeless_node::named::<DeliveryPolicy>())]
    pub delivery: DeliveryPolicy,
    /// Standard deviation σ of Gaussian measurement noise added to every delivered state (0: none).
    #[arg(long, default_value_t = 0.0)]
    pub obs_noise: f64,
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
        let dt = match self.capture_rate {
            Some(rate) if !(rate.is_finite() && rate > 0.0) => {
                return Err(UsageError::new("capture-rate", format!("{rate} (must be > 0)")).into())
            }
            Some(_) if self.latency_dist.is_none() => {
                return Err(UsageError::new("capture-rate", "needs --latency-dist").into())
            }
            Some(rate) => 1.0 / rate,
            None => dt,
        };
        Ok(match self.intervals {
            IntervalKind::Normal => IntervalDistribution::normal(dt, self.jitter)?,
            kind => IntervalDistribution::new(kind, dt, self.err)?,
        })
    }

    /// The pipeline's latency distribution, if one is configured (an empirical file is read here).
    pub fn latency_dist(&self) -> anyhow::Result<Option<LatencyDistribution>> {
        let Some(spec) = &self.latency_dist else { return Ok(None) };
        if self.latency != 0.0 {
            return Err(UsageError::new("latency-dist", "give --latency or --latency-dist, not both").into());
        }
        let usage = |e: String| anyhow::Error::from(UsageError::new("latency-dist", e));
        match spec.strip_prefix("empirical:") {
            Some(path) => {
                let text = std::fs::read_to_string(path).map_err(|e| usage(format!("cannot read {path}: {e}")))?;
                let values: Vec<f64> = text
                    .lines()
                    .filter_map(|l| l.split(',').next().map(str::trim))
                    .filter(|v| !v.is_empty())
                    .filter_map(|v| v.parse::<f64>().ok())
                    .collect();
                LatencyDistribution::empirical(values).map(Some).map_err(|e| usage(format!("{path}: {e}")))
            }
            None => LatencyDistribution::parse(spec).map(Some).map_err(|e| usage(e.to_string())),
        }
    }
}
