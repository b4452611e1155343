//! Exact zero-order-hold discretisation for an arbitrary interval.

use nalgebra::{DMatrix, DVector};

use super::LqrTask;
use crate::error::{positive, Result};

/// x(t + h) = Φx(t) + Γu for u held constant over [t, t + h]: exact, from exp([[A, B], [0, 0]]·h).
#[derive(Debug, Clone, PartialEq)]
pub struct ZohStep {
    /// The interval h.
    pub h: f64,
    /// State transition e^{Ah}.
    pub phi: DMatrix<f64>,
    /// Input response ∫₀ʰ e^{As} ds B.
    pub gamma: DMatrix<f64>,
}

impl ZohStep {
    /// The exact step of `task` over an interval `h > 0`.
    pub fn new(task: &LqrTask, h: f64) -> Result<Self> {
        positive("h", h)?;
        let (n, m) = (task.n(), task.m());
        let mut block = DMatrix::zeros(n + m, n + m);
        block.view_mut((0, 0), (n, n)).copy_from(&task.a);
        block.view_mut((0, n), (n, m)).copy_from(&task.b);
        let e = (block * h).exp();
        Ok(Self { h, phi: e.view((0, 0), (n, n)).into_owned(), gamma: e.view((0, n), (n, m)).into_owned() })
    }

    /// The state after the interval.
    pub fn apply(&self, x: &DVector<f64>, u: &DVector<f64>) -> DVector<f64> {
        &self.phi * x + &self.gamma * u
    }
}
