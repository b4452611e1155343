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
    pub fn control(&self, t: f64, x: &[f64]) -> Vec<f64> {
        match self {
            Self::Feedback(p) => {
                let m = p.n_outputs();
                let mut u = DMatrix::zeros(m, 1);
                let mut scratch = vec![0.0; p.scratch_len(1)];
                p.forward(DMatrixView::from_slice(x, x.len(), 1), u.as_view_mut(), &mut scratch);
                u.as_slice().to_vec()
            }
            Self::TimeVarying { knots, gains } => {
                let k = interpolate(knots, gains, t);
                (k * nalgebra::DVector::from_column_slice(x)).as_slice().to_vec()
            }
        }
    }
}

/// K(t) linear between knots, constant outside.
pub fn interpolate(knots: &[f64], gains: &[DMatrix<f64>], t: f64) -> DMatrix<f64> {
    let i = knots.partition_point(|&s| s <= t);
    if i == 0 {
        return gains[0].clone();
    }
    if i >= knots.len() {
        return gains[knots.len() - 1].clone();
    }
    let w = (t - knots[i - 1]) / (knots[i] - knots[i - 1]);
    &gains[i - 1] * (1.0 - w) + &gains[i] * w
}
