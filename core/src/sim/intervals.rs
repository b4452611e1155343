//! Distributions of the control interval: how inconsistent time discretisation is simulated.

use rand::Rng;
use rand_distr::{Distribution, Exp, Normal};

use crate::error::{positive, CoreError, Result};

/// The family an interval is drawn from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum IntervalKind {
    /// U[dt/e, dt·e] (the paper's Experiment 2; e = 1 is consistent).
    Uniform,
    /// Exponential with mean dt (harsher: no lower bound).
    Exponential,
    /// N(dt, (jitter·dt)²), truncated below at dt/10.
    Normal,
}

crate::named_enum!(IntervalKind, "intervals" { Uniform => "uniform", Exponential => "exponential", Normal => "normal" });

/// Control intervals around a nominal dt.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct IntervalDistribution {
    /// Nominal interval dt.
    pub dt: f64,
    /// Error rate e ≥ 1 (uniform only).
    pub err: f64,
    /// The family.
    pub kind: IntervalKind,
    /// Relative standard deviation (normal only).
    #[serde(default)]
    pub jitter: f64,
}

/// Exponential draws are floored here so an episode always ends.
const MIN_INTERVAL: f64 = 1e-9;

impl IntervalDistribution {
    /// A validated distribution.
    pub fn new(kind: IntervalKind, dt: f64, err: f64) -> Result<Self> {
        positive("dt", dt)?;
        if !(err.is_finite() && err >= 1.0) {
            return Err(CoreError::InvalidParameter { field: "err", value: err, reason: "must be finite and >= 1" });
        }
        Ok(Self { dt, err, kind, jitter: 0.0 })
    }

    /// N(dt, (jitter·dt)²) intervals, truncated below at dt/10.
    pub fn normal(dt: f64, jitter: f64) -> Result<Self> {
        if !(jitter.is_finite() && jitter >= 0.0) {
            return Err(CoreError::InvalidParameter {
                field: "jitter",
                value: jitter,
                reason: "must be finite and >= 0",
            });
        }
        Ok(Self { jitter, ..Self::new(IntervalKind::Normal, dt, 1.0)? })
    }

    /// Consistent intervals of exactly dt.
    pub fn consistent(dt: f64) -> Result<Self> {
        Self::new(IntervalKind::Uniform, dt, 1.0)
    }

    /// Draws one interval.
    pub fn sample<R: Rng>(&self, rng: &mut R) -> f64 {
        match self.kind {
            IntervalKind::Uniform if self.err == 1.0 => self.dt,
            IntervalKind::Uniform => rng.random_range(self.dt / self.err..=self.dt * self.err),
            IntervalKind::Exponential => {
                let exp = Exp::new(1.0 / self.dt).expect("dt validated > 0");
                exp.sample(rng).max(MIN_INTERVAL)
            }
            IntervalKind::Normal => {
                let normal = Normal::new(self.dt, self.jitter * self.dt).expect("jitter validated >= 0");
                normal.sample(rng).max(self.dt / 10.0)
            }
        }
    }
}
