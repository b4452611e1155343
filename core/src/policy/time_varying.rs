//! u = K(t)x with K piecewise-linear in time on knots over [0, T]: a policy class that can follow
//! the finite-horizon optimum's time-varying gain, trained by the same adjoint.

use nalgebra::{DMatrix, DMatrixView, DMatrixViewMut};

use super::Policy;
use crate::error::{CoreError, Result};

/// u = K(t)x, K(t) = (1 − w)K_i + w K_{i+1} between knots t_i ≤ t < t_{i+1} (constant outside),
/// K equally spaced knots on [0, T]. Parameters: the K gains (m×n, column-major), one after another.
#[derive(Debug, Clone)]
pub struct TvLinearPolicy {
    n: usize,
    m: usize,
    knots: Vec<f64>,
    params: Vec<f64>,
}

impl TvLinearPolicy {
    /// The zero gain at `knots` (≥ 2) equally spaced knots over [0, `horizon`].
    pub fn zeros(n: usize, m: usize, knots: usize, horizon: f64) -> Result<Self> {
        crate::error::nonzero("n", n)?;
        crate::error::nonzero("m", m)?;
        crate::error::positive("horizon", horizon)?;
        if knots < 2 {
            return Err(CoreError::InvalidDimension {
                field: "policy",
                reason: "tv-linear:K needs K >= 2 knots".into(),
            });
        }
        let times = (0..knots).map(|i| horizon * i as f64 / (knots - 1) as f64).collect();
        Ok(Self { n, m, knots: times, params: vec![0.0; knots * m * n] })
    }

    /// The knot interval of t and the weight of its right end.
    fn bracket(&self, t: f64) -> (usize, f64) {
        let last = self.knots.len() - 1;
        let span = self.knots[last];
        if t <= 0.0 {
            return (0, 0.0);
        }
        if t >= span {
            return (last, 0.0);
        }
        let s = t / span * last as f64;
        let i = (s.floor() as usize).min(last - 1);
        (i, s - i as f64)
    }

    fn gain(&self, i: usize) -> DMatrixView<'_, f64> {
        let size = self.m * self.n;
        DMatrixView::from_slice(&self.params[i * size..(i + 1) * size], self.m, self.n)
    }
}

impl Policy for TvLinearPolicy {
    fn n_inputs(&self) -> usize {
        self.n
    }
    fn n_outputs(&self) -> usize {
        self.m
    }
    fn params(&self) -> &[f64] {
        &self.params
    }
    fn params_mut(&mut self) -> &mut [f64] {
        &mut self.params
    }
    fn scratch_len(&self, _batch: usize) -> usize {
        0
    }
    fn forward(&self, t: f64, x: DMatrixView<f64>, mut u: DMatrixViewMut<f64>, _scratch: &mut [f64]) {
        let (i, w) = self.bracket(t);
        u.gemm(1.0 - w, &self.gain(i), &x, 0.0);
        if w > 0.0 {
            u.gemm(w, &self.gain(i + 1), &x, 1.0);
        }
    }
    fn vjp(
        &self,
        t: f64,
        x: DMatrixView<f64>,
        u_bar: DMatrixView<f64>,
        mut x_bar: DMatrixViewMut<f64>,
        p_bar: &mut [f64],
        _scratch: &mut [f64],
    ) {
        let (i, w) = self.bracket(t);
        let size = self.m * self.n;
        // x̄ += K(t)ᵀŪ; K̄_i += (1 − w) Ū Xᵀ, K̄_{i+1} += w Ū Xᵀ.
        for (k, weight) in [(i, 1.0 - w), (i + 1, w)] {
            if weight == 0.0 {
                continue;
            }
            x_bar.gemm_tr(weight, &self.gain(k), &u_bar, 1.0);
            let mut k_bar = DMatrixViewMut::from_slice(&mut p_bar[k * size..(k + 1) * size], self.m, self.n);
            for j in 0..x.ncols() {
                k_bar.ger(weight, &u_bar.column(j), &x.column(j), 1.0);
            }
        }
    }
    fn clone_box(&self) -> Box<dyn Policy> {
        Box::new(self.clone())
    }
    fn as_time_varying(&self) -> Option<(Vec<f64>, Vec<DMatrix<f64>>)> {
        Some((self.knots.clone(), (0..self.knots.len()).map(|i| self.gain(i).into_owned()).collect()))
    }
}
