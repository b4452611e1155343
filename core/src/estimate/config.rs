//! The filter's settings: its process noise, its start, its gate and its bounds.

use crate::error::{CoreError, Result};

/// How the filter weighs its model against the sensor, and when it gives up on either.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FilterConfig {
    /// Qc's diagonal: the process noise intensity of each state coordinate (units²/s): how
    /// far the model is trusted over an interval.
    pub process_noise: Vec<f64>,
    /// The mean of the unmeasured coordinates at the first measurement (and after a reset).
    pub initial_mean: Vec<f64>,
    /// σ of the unmeasured coordinates at the first measurement (and after a reset).
    pub initial_std: Vec<f64>,
    /// A measurement whose innovation has Mahalanobis distance² above gate²·dim(y) is rejected.
    pub gate: f64,
    /// After this many rejections in a row the filter restarts from the measurement.
    pub resets_after: usize,
    /// The bound on every variance of P.
    pub max_variance: f64,
    /// The floor on the innovation's variances (a sensor with σ = 0 stays invertible).
    pub min_variance: f64,
}

impl FilterConfig {
    /// Defaults for an n-state with process noise `q` on every coordinate: unmeasured
    /// coordinates start at 0 with σ = 1, a 5σ gate, a reset after 5 rejections in a row.
    pub fn new(n: usize, q: f64) -> Self {
        Self {
            process_noise: vec![q; n],
            initial_mean: vec![0.0; n],
            initial_std: vec![1.0; n],
            gate: 5.0,
            resets_after: 5,
            max_variance: 1e6,
            min_variance: 1e-12,
        }
    }

    /// Checks the lengths against n and the ranges, naming the field.
    pub fn validate(&self, n: usize) -> Result<()> {
        for (field, v) in [
            ("process_noise", &self.process_noise),
            ("initial_mean", &self.initial_mean),
            ("initial_std", &self.initial_std),
        ] {
            if v.len() != n {
                return Err(CoreError::InvalidDimension {
                    field,
                    reason: format!("{} values for a state of dimension {n}", v.len()),
                });
            }
            crate::error::all_finite(field, v)?;
        }
        let nonnegative = |field, v: &[f64]| match v.iter().find(|x| **x < 0.0) {
            Some(x) => Err(CoreError::InvalidParameter { field, value: *x, reason: "must be >= 0" }),
            None => Ok(()),
        };
        nonnegative("process_noise", &self.process_noise)?;
        nonnegative("initial_std", &self.initial_std)?;
        crate::error::positive("gate", self.gate)?;
        crate::error::positive("max_variance", self.max_variance)?;
        crate::error::positive("min_variance", self.min_variance)?;
        crate::error::nonzero("resets_after", self.resets_after)?;
        Ok(())
    }
}
