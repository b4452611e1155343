//! A control law u = π(t, x): what a controller applies, an evaluator scores and a learner acts with.

use nalgebra::{DMatrix, DMatrixView, DMatrixViewMut};

use super::{LinearPolicy, Policy};

/// A control law: a state-feedback policy, or a gain that varies in time.
#[derive(Debug, Clone)]
pub enum ControlLaw {
    /// A state-feedback policy u = π(x).
    Feedback(Box<dyn Policy>),
    /// u = K(t)x, K linear between knots, constant outside them (certainty equivalence's gain).
    TimeVarying {
        /// Knot times, increasing.
        knots: Vec<f64>,
        /// Gains (m×n) at the knots.
        gains: Vec<DMatrix<f64>>,
    },
}

impl ControlLaw {
    /// The zero law for (n, m).
    pub fn zero(n: usize, m: usize) -> Self {
        Self::Feedback(Box::new(LinearPolicy::zeros(n, m, false).expect("n, m >= 1 checked by the caller")))
    }

    /// Control dimension m.
    pub fn n_outputs(&self) -> usize {
        match self {
            Self::Feedback(p) => p.n_outputs(),
            Self::TimeVarying { gains, .. } => gains[0].nrows(),
        }
    }

    /// Writes u = π(t, x) into `u`. `scratch` grows once to the policy's need, then is reused.
    pub fn control_into(&self, t: f64, x: &[f64], u: &mut [f64], scratch: &mut Vec<f64>) {
        let xv = DMatrixView::from_slice(x, x.len(), 1);
        let m = u.len();
        let mut out = DMatrixViewMut::from_slice(u, m, 1);
        match self {
            Self::Feedback(p) => {
                scratch.resize(p.scratch_len(1), 0.0);
                p.forward(t, xv, out, scratch);
            }
            Self::TimeVarying { knots, gains } => {
                // (1 − w)·K_i x + w·K_{i+1} x: the same as interpolating K, without building it.
                let (i, w) = bracket(knots, t);
                out.gemm(1.0 - w, &gains[i], &xv, 0.0);
                if w > 0.0 {
                    out.gemm(w, &gains[i + 1], &xv, 1.0);
                }
            }
        }
    }

    /// u = π(t, x), allocating the result.
    pub fn control(&self, t: f64, x: &[f64]) -> Vec<f64> {
        let mut u = vec![0.0; self.n_outputs()];
        self.control_into(t, x, &mut u, &mut Vec::new());
        u
    }

    /// K(t) of a time-varying law, written into `k` (m×n); `None` for a feedback policy.
    pub fn gain_at(&self, t: f64, k: &mut DMatrix<f64>) -> Option<()> {
        let Self::TimeVarying { knots, gains } = self else { return None };
        match bracket(knots, t) {
            (i, w) if w > 0.0 => {
                k.copy_from(&gains[i]);
                *k *= 1.0 - w;
                *k += &gains[i + 1] * w;
            }
            (i, _) => k.copy_from(&gains[i]),
        }
        Some(())
    }
}

/// The knot interval of t and the weight of its right end (0 outside the knots: constant there).
fn bracket(knots: &[f64], t: f64) -> (usize, f64) {
    let i = knots.partition_point(|&s| s <= t);
    if i == 0 {
        (0, 0.0)
    } else if i >= knots.len() {
        (knots.len() - 1, 0.0)
    } else {
        (i - 1, (t - knots[i - 1]) / (knots[i] - knots[i - 1]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn time_varying_control_equals_the_interpolated_gain_times_x() {
        let knots = vec![0.0, 0.5, 1.0];
        let gains: Vec<DMatrix<f64>> =
            (0..3).map(|g| DMatrix::from_fn(2, 3, |i, j| (g * 7 + i * 3 + j) as f64 * 0.1 - 0.4)).collect();
        let law = ControlLaw::TimeVarying { knots, gains };
        let x = [0.3, -1.2, 0.7];
        let mut k = DMatrix::zeros(2, 3);
        for &t in &[-0.1, 0.0, 0.2, 0.5, 0.8, 1.0, 1.3] {
            law.gain_at(t, &mut k).unwrap();
            let expected = &k * nalgebra::DVector::from_column_slice(&x);
            let got = law.control(t, &x);
            assert!(got.iter().zip(expected.iter()).all(|(a, b)| (a - b).abs() < 1e-12), "t = {t}");
        }
    }
}
