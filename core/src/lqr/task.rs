//! The random LQR task of the paper's Section 4.1.1.

use nalgebra::DMatrix;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::error::{nonzero, positive, CoreError, Result};

/// Spectral scale of A: entries are N(0, A_SCALE²/n), so eigenvalues fill a disk of radius
/// about A_SCALE and roughly half the modes are unstable.
pub const A_SCALE: f64 = 3.0;
/// Scale of the control cost R (small R: control is cheap, so the optimum is far below J(0)).
pub const R_SCALE: f64 = 0.1;

/// ẋ = Ax + Bu, g = xᵀQx + uᵀRu on [0, T], x0 ~ N(0, I).
///
/// `random(n, m, seed)` draws (with ChaCha8, the same on every machine):
/// A_ij ~ N(0, A_SCALE²/n); B_ij ~ N(0, 1/m); Q = I + WWᵀ/n with W_ij ~ N(0, 1) (n×n), so
/// 1 ≤ λ(Q) ≲ 5; R = R_SCALE·(I + VVᵀ/m) with V_ij ~ N(0, 1) (m×m), so cond(R) ≲ 5.
#[derive(Debug, Clone, PartialEq)]
pub struct LqrTask {
    /// State matrix (n×n).
    pub a: DMatrix<f64>,
    /// Input matrix (n×m).
    pub b: DMatrix<f64>,
    /// State cost (n×n, symmetric positive definite).
    pub q: DMatrix<f64>,
    /// Control cost (m×m, symmetric positive definite).
    pub r: DMatrix<f64>,
    /// Horizon T.
    pub horizon: f64,
}

impl LqrTask {
    /// Draws a task of state dimension `n` and control dimension `m` from `seed`, T = 1.
    pub fn random(n: usize, m: usize, seed: u64) -> Result<Self> {
        Self::random_scaled(n, m, seed, A_SCALE, R_SCALE)
    }

    /// As [`LqrTask::random`] with explicit scales of A and R.
    pub fn random_scaled(n: usize, m: usize, seed: u64, a_scale: f64, r_scale: f64) -> Result<Self> {
        nonzero("n", n)?;
        positive("a_scale", a_scale)?;
        positive("r_scale", r_scale)?;
        nonzero("m", m)?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7469_6d65_6c65_7373);
        let mut normal = |rows: usize, cols: usize, std: f64| {
            DMatrix::from_fn(rows, cols, |_, _| {
                let z: f64 = StandardNormal.sample(&mut rng);
                std * z
            })
        };
        let a = normal(n, n, a_scale / (n as f64).sqrt());
        let b = normal(n, m, 1.0 / (m as f64).sqrt());
        let w = normal(n, n, 1.0);
        let v = normal(m, m, 1.0);
        let q = DMatrix::identity(n, n) + &w * w.transpose() / n as f64;
        let r = (DMatrix::identity(m, m) + &v * v.transpose() / m as f64) * r_scale;
        Self::new(a, b, q, r, 1.0)
    }

    /// A task from explicit matrices, validated.
    pub fn new(a: DMatrix<f64>, b: DMatrix<f64>, q: DMatrix<f64>, r: DMatrix<f64>, horizon: f64) -> Result<Self> {
        let n = nonzero("n", a.nrows())?;
        let m = nonzero("m", b.ncols())?;
        positive("horizon", horizon)?;
        let shape = |field: &'static str, mat: &DMatrix<f64>, rows: usize, cols: usize| {
            if mat.shape() != (rows, cols) {
                return Err(CoreError::InvalidDimension {
                    field,
                    reason: format!("expected {rows}x{cols}, got {}x{}", mat.nrows(), mat.ncols()),
                });
            }
            crate::error::all_finite(field, mat.as_slice())
        };
        shape("a", &a, n, n)?;
        shape("b", &b, n, m)?;
        shape("q", &q, n, n)?;
        shape("r", &r, m, m)?;
        if r.clone().cholesky().is_none() {
            return Err(CoreError::Singular { what: "r (must be positive definite)" });
        }
        Ok(Self { a, b, q, r, horizon })
    }

    /// State dimension n.
    pub fn n(&self) -> usize {
        self.a.nrows()
    }

    /// Control dimension m.
    pub fn m(&self) -> usize {
        self.b.ncols()
    }

    /// The continuous dynamics ẋ = Ax + Bu.
    pub fn derivative(&self, x: &[f64], u: &[f64]) -> Vec<f64> {
        let x = nalgebra::DVectorView::from_slice(x, self.n());
        let u = nalgebra::DVectorView::from_slice(u, self.m());
        (&self.a * x + &self.b * u).as_slice().to_vec()
    }

    /// The stage cost g(x, u) = xᵀQx + uᵀRu.
    pub fn stage_cost(&self, x: &[f64], u: &[f64]) -> f64 {
        let x = nalgebra::DVectorView::from_slice(x, self.n());
        let u = nalgebra::DVectorView::from_slice(u, self.m());
        x.dot(&(&self.q * x)) + u.dot(&(&self.r * u))
    }

    /// Expected cost of doing nothing, J(u = 0).
    pub fn zero_cost(&self) -> f64 {
        super::linear_policy_cost(self, &DMatrix::zeros(self.m(), self.n()))
    }
}
