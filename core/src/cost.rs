//! The quadratic stage cost around a set point, which every task and every gradient shares.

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
}

impl QuadraticCost {
    /// The cost around the origin (x* = 0, u* = 0): the LQR task's.
    pub fn at_origin(q: DMatrix<f64>, r: DMatrix<f64>) -> Self {
        let (n, m) = (q.nrows(), r.nrows());
        Self { q, r, x_star: DVector::zeros(n), u_star: DVector::zeros(m) }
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

    /// g(x, u).
    pub fn stage(&self, x: &[f64], u: &[f64]) -> f64 {
        let dx = DVector::from_column_slice(x) - &self.x_star;
        let du = DVector::from_column_slice(u) - &self.u_star;
        dx.dot(&(&self.q * &dx)) + du.dot(&(&self.r * &du))
    }
}
