//! The quadratic stage cost around a set point, which every task and every gradient shares.
//! An angle coordinate is measured by its chord instead of its difference: e = 2 sin(Δ/2), so
//! e² = 2(1 − cos Δ) is periodic (no 2π jump), smooth, and equal to Δ² to second order.

use nalgebra::{DMatrix, DVector};

use crate::error::{all_finite, CoreError, Result};

/// g(x, u) = (x − x*)ᵀQ(x − x*) + (u − u*)ᵀR(u − u*).
#[derive(Debug, Clone, PartialEq)]
pub struct QuadraticCost {
    /// State weight (n×n, symmetric positive semi-definite).
    pub q: DMatrix<f64>,
    /// Control weight (m×m, symmetric positive definite).
    pub r: DMatrix<f64>,
    /// The state set point x*.
    pub x_star: DVector<f64>,
    /// The control set point u*.
    pub u_star: DVector<f64>,
    /// Which state coordinates are angles (empty: none). Those enter by their chord.
    pub periodic: Vec<bool>,
}

impl QuadraticCost {
    /// The cost around the origin (x* = 0, u* = 0): the LQR task's.
    pub fn at_origin(q: DMatrix<f64>, r: DMatrix<f64>) -> Self {
        let (n, m) = (q.nrows(), r.nrows());
        Self { q, r, x_star: DVector::zeros(n), u_star: DVector::zeros(m), periodic: Vec::new() }
    }

    /// Whether coordinate `i` is an angle.
    pub fn is_periodic(&self, i: usize) -> bool {
        self.periodic.get(i).copied().unwrap_or(false)
    }

    /// The deviation of coordinate `i` from the set point, `d` = x_i − x*_i: d itself, or the
    /// chord 2 sin(d/2) of an angle.
    pub fn deviation(&self, i: usize, d: f64) -> f64 {
        if self.is_periodic(i) {
            2.0 * (0.5 * d).sin()
        } else {
            d
        }
    }

    /// |x_i − x*_i| for `d` = x_i − x*_i: for an angle, the distance on the circle (≤ π).
    pub fn distance(&self, i: usize, d: f64) -> f64 {
        if self.is_periodic(i) {
            let pi = std::f64::consts::PI;
            ((d + pi).rem_euclid(2.0 * pi) - pi).abs()
        } else {
            d.abs()
        }
    }

    /// ∂deviation/∂x_i at `d`: 1, or cos(d/2) for an angle.
    pub fn deviation_slope(&self, i: usize, d: f64) -> f64 {
        if self.is_periodic(i) {
            (0.5 * d).cos()
        } else {
            1.0
        }
    }

    /// Checks shapes and finiteness, naming the bad field.
    pub fn validate(&self) -> Result<()> {
        let (n, m) = (self.q.nrows(), self.r.nrows());
        let square = |field: &'static str, mat: &DMatrix<f64>, k: usize| {
            if mat.shape() != (k, k) {
                return Err(CoreError::InvalidDimension { field, reason: format!("expected {k}x{k}") });
            }
            all_finite(field, mat.as_slice())
        };
        square("q", &self.q, n)?;
        square("r", &self.r, m)?;
        if self.x_star.len() != n || self.u_star.len() != m {
            return Err(CoreError::InvalidDimension { field: "set point", reason: format!("expected ({n}, {m})") });
        }
        all_finite("x_star", self.x_star.as_slice())?;
        all_finite("u_star", self.u_star.as_slice())?;
        if !self.periodic.is_empty() && self.periodic.len() != n {
            return Err(CoreError::InvalidDimension {
                field: "periodic",
                reason: format!("expected {n} entries or none"),
            });
        }
        if self.r.clone().cholesky().is_none() {
            return Err(CoreError::Singular { what: "r (must be positive definite)" });
        }
        Ok(())
    }

    /// State dimension n.
    pub fn n(&self) -> usize {
        self.q.nrows()
    }

    /// Control dimension m.
    pub fn m(&self) -> usize {
        self.r.nrows()
    }

    /// g(x, u) = eᵀQe + (u − u*)ᵀR(u − u*), e the deviations (chords for angles).
    pub fn stage(&self, x: &[f64], u: &[f64]) -> f64 {
        let mut dx = DVector::from_column_slice(x) - &self.x_star;
        for (i, d) in dx.iter_mut().enumerate() {
            *d = self.deviation(i, *d);
        }
        let du = DVector::from_column_slice(u) - &self.u_star;
        dx.dot(&(&self.q * &dx)) + du.dot(&(&self.r * &du))
    }
}
