//! From wire policies to control laws.

use nalgebra::{DMatrix, DMatrixView};
use thiserror::Error;
use timeless_core::policy::{LinearPolicy, MlpPolicy, Policy};
use timeless_msgs::{PolicyKind, PolicyMsg};

/// A wire policy that cannot be used here.
#[derive(Debug, Error)]
pub enum PolicyError {
    /// Its dimensions do not match the plant.
    #[error("policy is for (n, m) = ({0}, {1}), the plant is ({2}, {3})")]
    Shape(usize, usize, usize, usize),
    /// The core rejected it.
    #[error(transparent)]
    Core(#[from] timeless_core::CoreError),
}

/// A control law u = π(t, x), built from a [`PolicyMsg`].
#[derive(Debug, Clone)]
pub enum ControlLaw {
    /// A state-feedback policy of the core.
    Feedback(Box<dyn Policy>),
    /// u = K(t)x, K linear between knots (certainty equivalence's time-varying gain).
    TimeVarying {
        /// Knot times.
        knots: Vec<f64>,
        /// Gains at the knots.
        gains: Vec<DMatrix<f64>>,
    },
}

impl ControlLaw {
    /// Builds the law of a wire policy for a plant of dimensions (n, m).
    pub fn from_msg(msg: &PolicyMsg, n: usize, m: usize) -> Result<Self, PolicyError> {
        let check =
            |pn: usize, pm: usize| if (pn, pm) == (n, m) { Ok(()) } else { Err(PolicyError::Shape(pn, pm, n, m)) };
        Ok(match &msg.kind {
            PolicyKind::Linear { n: pn, m: pm, bias } => {
                check(*pn, *pm)?;
                let mut p = LinearPolicy::zeros(n, m, *bias)?;
                p.params_mut().copy_from_slice(&msg.params);
                Self::Feedback(Box::new(p))
            }
            PolicyKind::Mlp { n: pn, m: pm, hidden } => {
                check(*pn, *pm)?;
                let mut p = MlpPolicy::new(n, m, *hidden, 0)?;
                p.params_mut().copy_from_slice(&msg.params);
                Self::Feedback(Box::new(p))
            }
            PolicyKind::TimeVaryingLinear { n: pn, m: pm, knots } => {
                check(*pn, *pm)?;
                let gains = msg.params.chunks(m * n).map(|c| DMatrix::from_column_slice(m, n, c)).collect();
                Self::TimeVarying { knots: knots.clone(), gains }
            }
        })
    }

    /// The zero law for (n, m).
    pub fn zero(n: usize, m: usize) -> Self {
        Self::Feedback(Box::new(LinearPolicy::zeros(n, m, false).expect("n, m validated by the caller")))
    }

    /// u = π(t, x).
    ///
    /// Runs in the controller's observation callback: the returned vector is the only
    /// allocation (the linear policy needs no scratch, and no gain matrix is interpolated).
    pub fn control(&self, t: f64, x: &[f64]) -> Vec<f64> {
        let xv = DMatrixView::from_slice(x, x.len(), 1);
        match self {
            Self::Feedback(p) => {
                let m = p.n_outputs();
                let mut u = vec![0.0; m];
                let mut scratch = vec![0.0; p.scratch_len(1)];
                p.forward(xv, nalgebra::DMatrixViewMut::from_slice(&mut u, m, 1), &mut scratch);
                u
            }
            Self::TimeVarying { knots, gains } => {
                // u = (1 − w)·K_i x + w·K_{i+1} x, the same as interpolating K first.
                let m = gains[0].nrows();
                let mut u = vec![0.0; m];
                let mut out = nalgebra::DMatrixViewMut::from_slice(&mut u, m, 1);
                let (i, w) = bracket(knots, t);
                out.gemm(1.0 - w, &gains[i], &xv, 0.0);
                if w > 0.0 {
                    out.gemm(w, &gains[i + 1], &xv, 1.0);
                }
                u
            }
        }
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

/// K(t) linear between knots, constant outside.
pub fn interpolate(knots: &[f64], gains: &[DMatrix<f64>], t: f64) -> DMatrix<f64> {
    match bracket(knots, t) {
        (i, w) if w > 0.0 => &gains[i] * (1.0 - w) + &gains[i + 1] * w,
        (i, _) => gains[i].clone(),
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
        let law = ControlLaw::TimeVarying { knots: knots.clone(), gains: gains.clone() };
        let x = [0.3, -1.2, 0.7];
        for &t in &[-0.1, 0.0, 0.2, 0.5, 0.8, 1.0, 1.3] {
            let expected = interpolate(&knots, &gains, t) * nalgebra::DVector::from_column_slice(&x);
            let got = law.control(t, &x);
            assert!(got.iter().zip(expected.iter()).all(|(a, b)| (a - b).abs() < 1e-12), "t = {t}");
        }
    }
}
