//! Whitened coordinates z = Lᵀx (Q = LLᵀ) for an affine model under a linear policy. The stage
//! cost xᵀQx is zᵀz there, so neither the right-hand side nor the VJP multiplies by Q: on
//! (64, 8) that was 42 % of a gradient's multiply-adds (docs/benchmarks.md). The closed loop is
//! the same one, so costs and gradients agree to the solver's tolerance (its error control
//! now sees z instead of x).

use nalgebra::DMatrix;

use crate::cost::QuadraticCost;
use crate::error::Result;
use crate::model::AffineModel;
use crate::policy::{LinearPolicy, Policy};

/// The closed loop of an affine model and a linear policy, in whitened coordinates.
#[derive(Debug, Clone)]
pub struct WhitenedProblem {
    /// Ã = Lᵀ(A − σI)L⁻ᵀ, B̃ = LᵀB, b̃ = Lᵀb.
    pub model: AffineModel,
    /// u = K̃z + k0 with K̃ = KL⁻ᵀ.
    pub policy: LinearPolicy,
    /// Q̃ = I, R and the origin as before.
    pub cost: QuadraticCost,
    /// Z0 = LᵀX0.
    pub x0: DMatrix<f64>,
    /// Lᵀ (upper triangular).
    l_t: DMatrix<f64>,
}

impl WhitenedProblem {
    /// The problem of `model` damped by `sigma` under `policy` with `cost` from `x0`, whitened;
    /// `None` where that does not apply: a policy that is not linear, angles or a set point
    /// away from the origin in the cost, or a Q that is not positive definite.
    pub fn new(
        model: &AffineModel,
        sigma: f64,
        policy: &dyn Policy,
        cost: &QuadraticCost,
        x0: &DMatrix<f64>,
    ) -> Option<Result<Self>> {
        let (k, k0) = policy.as_affine()?;
        let away = cost.x_star.iter().chain(cost.u_star.iter()).any(|v| *v != 0.0);
        if away || cost.periodic.iter().any(|p| *p) {
            return None;
        }
        let l = cost.q.clone().cholesky()?.unpack();
        let l_t = l.transpose();
        let (n, m) = (k.ncols(), k.nrows());
        let mut a = model.wx().clone();
        for i in 0..n {
            a[(i, i)] -= sigma;
        }
        // Ã = (LᵀA)L⁻ᵀ, i.e. L·Ãᵀ = (LᵀA)ᵀ; K̃ = KL⁻ᵀ, i.e. L·K̃ᵀ = Kᵀ.
        let a_tilde = l.solve_lower_triangular(&(&l_t * &a).transpose())?.transpose();
        let k_tilde = l.solve_lower_triangular(&k.transpose())?.transpose();
        let whitened = AffineModel::with_bias(a_tilde, &l_t * model.wu(), &l_t * model.bias());
        let biased = policy.params().len() > m * n;
        let built = LinearPolicy::zeros(n, m, biased).map(|mut p| {
            let params = p.params_mut();
            params[..m * n].copy_from_slice(k_tilde.as_slice());
            if biased {
                params[m * n..].copy_from_slice(k0.as_slice());
            }
            p
        });
        Some(built.map(|policy| Self {
            model: whitened,
            policy,
            cost: QuadraticCost::at_origin(DMatrix::identity(n, n), cost.r.clone()),
            x0: &l_t * x0,
            l_t,
        }))
    }

    /// The gradient in (K, k0) from the one in (K̃, k0), in place: G = G̃L⁻¹, i.e. Lᵀ·Gᵀ = G̃ᵀ.
    pub fn pull_back(&self, grad: &mut [f64]) {
        let n = self.l_t.nrows();
        let m = self.cost.r.nrows();
        let g_tilde = DMatrix::from_column_slice(m, n, &grad[..m * n]);
        if let Some(g_t) = self.l_t.solve_upper_triangular(&g_tilde.transpose()) {
            grad[..m * n].copy_from_slice(g_t.transpose().as_slice());
        }
    }
}
