//! What a sensor gives: y = selected components of x plus Gaussian noise, each with its own σ
//! (an encoder's angle and a gyro's rate differ). The draw itself is the simulation's (its
//! seeds' `measure`), from the observation-noise stream, so perception and an in-process run
//! measure the same y.
//!
//! Angles stay angles: the noise is added to the angle and the measurement stays on the plant's
//! branch, so θ + ε and θ + ε + 2π are one reading; an estimator compares them on the circle.

use nalgebra::{DMatrix, DVector};

use crate::error::{CoreError, Result};

/// Which coordinates a sensor measures and with what noise.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Sensor {
    /// The state dimension n.
    n: usize,
    /// The measured coordinates of x, in order (y_j = x_{measured[j]}).
    measured: Vec<usize>,
    /// σ of each measured coordinate (same order as `measured`).
    sigma: Vec<f64>,
    /// Whether each measured coordinate is an angle (compared modulo 2π).
    periodic: Vec<bool>,
}

impl Sensor {
    /// Every coordinate of an n-state measured with the same σ, none periodic: what
    /// perception's scalar `obs_noise` has always done.
    pub fn full(n: usize, sigma: f64) -> Result<Self> {
        Self::new(n, (0..n).collect(), vec![sigma; n], vec![false; n])
    }

    /// A sensor of an n-state measuring `measured` with per-coordinate `sigma` (one value for
    /// all, or one per measured coordinate) and `periodic` flags per *state* coordinate (empty:
    /// none).
    pub fn new(n: usize, measured: Vec<usize>, sigma: Vec<f64>, periodic: Vec<bool>) -> Result<Self> {
        if measured.is_empty() {
            return Err(CoreError::InvalidDimension { field: "measured", reason: "measures no coordinate".into() });
        }
        if let Some(i) = measured.iter().find(|i| **i >= n) {
            return Err(CoreError::InvalidDimension {
                field: "measured",
                reason: format!("coordinate {i} of a state of dimension {n}"),
            });
        }
        if (1..measured.len()).any(|k| measured[k] <= measured[k - 1]) {
            return Err(CoreError::InvalidDimension {
                field: "measured",
                reason: format!("{measured:?} must be increasing, without repeats"),
            });
        }
        let sigma = match sigma.len() {
            1 => vec![sigma[0]; measured.len()],
            k if k == measured.len() => sigma,
            k => {
                return Err(CoreError::InvalidDimension {
                    field: "sigma",
                    reason: format!(
                        "{k} values for {} measured coordinates (give 1 or {})",
                        measured.len(),
                        measured.len()
                    ),
                })
            }
        };
        if let Some(s) = sigma.iter().find(|s| !(s.is_finite() && **s >= 0.0)) {
            return Err(CoreError::InvalidParameter { field: "sigma", value: *s, reason: "must be finite and >= 0" });
        }
        if !periodic.is_empty() && periodic.len() != n {
            return Err(CoreError::InvalidDimension {
                field: "periodic",
                reason: format!("{} flags for a state of dimension {n}", periodic.len()),
            });
        }
        let periodic = measured.iter().map(|i| periodic.get(*i).copied().unwrap_or(false)).collect();
        Ok(Self { n, measured, sigma, periodic })
    }

    /// The state dimension n.
    pub fn n(&self) -> usize {
        self.n
    }

    /// The measurement dimension (how many coordinates are measured).
    pub fn dim(&self) -> usize {
        self.measured.len()
    }

    /// The measured coordinates of x.
    pub fn measured(&self) -> &[usize] {
        &self.measured
    }

    /// σ of each measured coordinate.
    pub fn sigma(&self) -> &[f64] {
        &self.sigma
    }

    /// Whether each measured coordinate is an angle.
    pub fn periodic(&self) -> &[bool] {
        &self.periodic
    }

    /// Whether it measures the whole state.
    pub fn is_full(&self) -> bool {
        self.measured.len() == self.n
    }

    /// The same sensor with every σ scaled by `factor` (a datasheet that is off).
    pub fn scaled(&self, factor: f64) -> Self {
        Self { sigma: self.sigma.iter().map(|s| s * factor).collect(), ..self.clone() }
    }

    /// H (dim × n): y = Hx.
    pub fn h(&self) -> DMatrix<f64> {
        let mut h = DMatrix::zeros(self.dim(), self.n);
        for (j, i) in self.measured.iter().enumerate() {
            h[(j, *i)] = 1.0;
        }
        h
    }

    /// R = diag(σ²) (dim × dim).
    pub fn r(&self) -> DMatrix<f64> {
        DMatrix::from_diagonal(&DVector::from_iterator(self.dim(), self.sigma.iter().map(|s| s * s)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_partial_sensor_selects_its_coordinates_with_their_own_noise() {
        let s = Sensor::new(4, vec![0, 2], vec![0.0, 1e-3], vec![false, false, true, false]).unwrap();
        assert_eq!(s.periodic(), &[false, true]);
        assert_eq!(s.h(), DMatrix::from_row_slice(2, 4, &[1., 0., 0., 0., 0., 0., 1., 0.]));
        assert_eq!(s.r()[(1, 1)], 1e-6);
    }

    #[test]
    fn bad_sensors_are_refused_naming_the_field() {
        let field = |r: Result<Sensor>| match r.unwrap_err() {
            CoreError::InvalidDimension { field, .. } | CoreError::InvalidParameter { field, .. } => field,
            e => panic!("{e}"),
        };
        assert_eq!(field(Sensor::new(2, vec![], vec![0.1], vec![])), "measured");
        assert_eq!(field(Sensor::new(2, vec![2], vec![0.1], vec![])), "measured");
        assert_eq!(field(Sensor::new(2, vec![1, 0], vec![0.1], vec![])), "measured");
        assert_eq!(field(Sensor::new(2, vec![0, 1], vec![0.1, 0.2, 0.3], vec![])), "sigma");
        assert_eq!(field(Sensor::new(2, vec![0], vec![-1.0], vec![])), "sigma");
        assert_eq!(field(Sensor::new(2, vec![0], vec![f64::NAN], vec![])), "sigma");
        assert_eq!(field(Sensor::new(2, vec![0], vec![0.1], vec![true])), "periodic");
    }
}
