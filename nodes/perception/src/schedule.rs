//! The delivery schedule: how far apart consecutive observations arrive.

use anyhow::{bail, Result};
use rand::Rng;
use rand_distr::{Distribution, Exp, Normal};

/// The family of intervals.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ScheduleKind {
    /// U[dt/e, dt·e].
    Uniform {
        /// Error rate e ≥ 1.
        err: f64,
    },
    /// N(dt, (jitter·dt)²), truncated below at dt/10.
    Normal {
        /// Relative standard deviation.
        jitter: f64,
    },
    /// Exponential with mean dt (floored at 1 µs).
    Exponential,
}

/// Intervals around a nominal dt.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Schedule {
    kind: ScheduleKind,
    dt: f64,
}

impl Schedule {
    /// A validated schedule.
    pub fn new(kind: ScheduleKind, dt: f64) -> Result<Self> {
        if !(dt.is_finite() && dt > 0.0) {
            bail!("invalid value for `dt`: {dt} (must be > 0)");
        }
        match kind {
            ScheduleKind::Uniform { err } if !(err.is_finite() && err >= 1.0) => {
                bail!("invalid value for `err`: {err} (must be >= 1)")
            }
            ScheduleKind::Normal { jitter } if !(jitter.is_finite() && jitter >= 0.0) => {
                bail!("invalid value for `jitter`: {jitter} (must be >= 0)")
            }
            _ => Ok(Self { kind, dt }),
        }
    }

    /// Draws the next interval.
    pub fn sample<R: Rng>(&self, rng: &mut R) -> f64 {
        match self.kind {
            ScheduleKind::Uniform { err } if err == 1.0 => self.dt,
            ScheduleKind::Uniform { err } => rng.random_range(self.dt / err..=self.dt * err),
            ScheduleKind::Normal { jitter } => {
                let normal = Normal::new(self.dt, jitter * self.dt).expect("validated");
                normal.sample(rng).max(self.dt / 10.0)
            }
            ScheduleKind::Exponential => Exp::new(1.0 / self.dt).expect("validated").sample(rng).max(1e-6),
        }
    }
}
