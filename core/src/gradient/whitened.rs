//! Whitened coordinates z = Lᵀx (Q = LLᵀ) for an affine model under a linear policy. The stage
//! cost xᵀQx is zᵀz there, so neither the right-hand side nor the VJP multiplies by Q: on
//! (64, 8) that was 42 % of a gradient's multiply-adds (docs/benchmarks.md). The closed loop is
//! the same one, so costs and gradients agree to the solver's tolerance (its error control
//! now sees z instead of x).

use std::borrow::Cow;

use nalgebra::DMatrix;

use crate::cost::QuadraticCost;
use crate::error::Result;
use crate::model::AffineModel;
use crate::policy::{LinearPolicy, Policy};

/// What whitening one (Q, model) costs once: L with Q = LLᵀ and the model in z, undamped.
///
/// Q is fixed per task and the model for an episode's policy steps, so the learner keeps this
/// and makes each step's problem from it: the Cholesky factor and LᵀAL⁻ᵀ were about 5 % of a
/// (64, 8) gradient when made per step. A damped step (σ > 0, the annealing's first steps)
/// makes its own Ã.
#[derive(Debug, Clone)]
pub struct WhitenedBasis {
    /// The model and Q this basis was made for.
    source: (AffineModel, DMatrix<f64>),
    /// L (lower triangular) and Lᵀ.
    l: DMatrix<f64>,
    l_t: DMatrix<f64>,
    /// Lᵀ A L⁻ᵀ, Lᵀ B and Lᵀ b (undamped).
    model: AffineModel,
    /// Q̃ = I and the cost's R: every step's problem borrows these (with the model, 140 kB a
    /// (64, 8) step copied before).
    cost: QuadraticCost,
}

impl WhitenedBasis {
    /// The basis of `model` under `cost`; `None` where whitening does not apply: angles or a
    /// set point away from the origin in the cost, or a Q that is not positive definite.
    pub fn new(model: &AffineModel, cost: &QuadraticCost) -> Option<Self> {
        let away = cost.x_star.iter().chain(cost.u_star.iter()).any(|v| *v != 0.0);
        if away || cost.periodic.iter().any(|p| *p) {
            return None;
        }
        let l = cost.q.clone().cholesky()?.unpack();
        let l_t = l.transpose();
        // Ã = (LᵀA)L⁻ᵀ, i.e. L·Ãᵀ = (LᵀA)ᵀ.
        let a_tilde = l.solve_lower_triangular(&(&l_t * model.wx()).transpose())?.transpose();
        let whitened = AffineModel::with_bias(a_tilde, &l_t * model.wu(), &l_t * model.bias());
        let identity = QuadraticCost::at_origin(DMatrix::identity(l.nrows(), l.nrows()), cost.r.clone());
        Some(Self { source: (model.clone(), cost.q.clone()), l, l_t, model: whitened, cost: identity })
    }

    /// Whether this basis is the one of `model` under `cost`'s Q and R.
    pub fn fits(&self, model: &AffineModel, cost: &QuadraticCost) -> bool {
        self.source.0 == *model && self.source.1 == cost.q && self.cost.r == cost.r
    }

    /// The problem under `policy` from `x0` with the model damped by `sigma`; `None` where the
    /// policy is not linear.
    pub fn problem(
        &self,
        sigma: f64,
        policy: &dyn Policy,
        cost: &QuadraticCost,
        x0: &DMatrix<f64>,
    ) -> Option<Result<WhitenedProblem<'_>>> {
        let (k, k0) = policy.as_affine()?;
        let (n, m) = (k.ncols(), k.nrows());
        let model = if sigma == 0.0 {
            Cow::Borrowed(&self.model)
        } else {
            // Lᵀ(A − σI)L⁻ᵀ is Ã − σI up to rounding, but the damped steps are few (annealing)
            // and made as before, the learner's results stay bit for bit what they were.
            let mut a = self.source.0.wx().clone();
            for i in 0..n {
                a[(i, i)] -= sigma;
            }
            let a_tilde = self.l.solve_lower_triangular(&(&self.l_t * &a).transpose())?.transpose();
            Cow::Owned(AffineModel::with_bias(a_tilde, self.model.wu().clone(), self.model.bias().clone()))
        };
        // K̃ = KL⁻ᵀ, i.e. L·K̃ᵀ = Kᵀ.
        let k_tilde = self.l.solve_lower_triangular(&k.transpose())?.transpose();
        let biased = policy.params().len() > m * n;
        let built = LinearPolicy::zeros(n, m, biased).map(|mut p| {
            let params = p.params_mut();
            params[..m * n].copy_from_slice(k_tilde.as_slice());
            if biased {
                params[m * n..].copy_from_slice(k0.as_slice());
            }
            p
        });
        let whitened_cost = if cost.r == self.cost.r {
            Cow::Borrowed(&self.cost)
        } else {
            Cow::Owned(QuadraticCost::at_origin(DMatrix::identity(n, n), cost.r.clone()))
        };
        let mut z0 = DMatrix::zeros(n, x0.ncols());
        crate::kernels::gemm(1.0, &self.l_t, x0, 0.0, &mut z0);
        Some(built.map(|policy| WhitenedProblem {
            model,
            policy,
            cost: whitened_cost,
            x0: z0,
            l_t: Cow::Borrowed(&self.l_t),
        }))
    }
}

/// The closed loop of an affine model and a linear policy, in whitened coordinates; what does
/// not change from step to step is borrowed from its [`WhitenedBasis`].
#[derive(Debug, Clone)]
pub struct WhitenedProblem<'b> {
    /// Ã = Lᵀ(A − σI)L⁻ᵀ, B̃ = LᵀB, b̃ = Lᵀb.
    pub model: Cow<'b, AffineModel>,
    /// u = K̃z + k0 with K̃ = KL⁻ᵀ.
    pub policy: LinearPolicy,
    /// Q̃ = I, R and the origin as before.
    pub cost: Cow<'b, QuadraticCost>,
    /// Z0 = LᵀX0.
    pub x0: DMatrix<f64>,
    /// Lᵀ (upper triangular).
    l_t: Cow<'b, DMatrix<f64>>,
}

impl WhitenedProblem<'static> {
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
        policy.as_affine()?;
        let basis = WhitenedBasis::new(model, cost)?;
        Some(basis.problem(sigma, policy, cost, x0)?.map(WhitenedProblem::into_owned))
    }
}

impl WhitenedProblem<'_> {
    /// The problem with nothing borrowed.
    pub fn into_owned(self) -> WhitenedProblem<'static> {
        WhitenedProblem {
            model: Cow::Owned(self.model.into_owned()),
            policy: self.policy,
            cost: Cow::Owned(self.cost.into_owned()),
            x0: self.x0,
            l_t: Cow::Owned(self.l_t.into_owned()),
        }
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
