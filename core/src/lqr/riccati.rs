//! The finite-horizon optimum (Riccati differential equation) and certainty equivalence.

use nalgebra::{DMatrix, DMatrixView, DMatrixViewMut};

use super::LqrTask;
use crate::error::{CoreError, Result};
use crate::kernels;
use crate::ode::{integrate, DenseTrajectory, NoObserver, OdeSystem, SolveOptions, Tolerances};

/// −Ṗ = AᵀP + PA − PBR⁻¹BᵀP + Q, P(T) = 0, written in reversed time s = T − t.
struct RiccatiOde<'a> {
    task: &'a LqrTask,
    r_inv: DMatrix<f64>,
}

impl OdeSystem for RiccatiOde<'_> {
    fn dim(&self) -> usize {
        self.task.n() * self.task.n()
    }

    fn rhs(&mut self, _s: f64, y: &[f64], dydt: &mut [f64]) {
        let n = self.task.n();
        let p = DMatrixView::from_slice(y, n, n);
        let g = self.task.b.transpose() * p;
        let l = &self.r_inv * &g;
        let mut out = DMatrixViewMut::from_slice(dydt, n, n);
        out.copy_from(&self.task.q);
        kernels::gemm_tn(1.0, &self.task.a, &p, 1.0, &mut out);
        kernels::gemm(1.0, &p, &self.task.a, 1.0, &mut out);
        kernels::gemm_tn(-1.0, &g, &l, 1.0, &mut out);
        // P is symmetric, but rounding is not: on an unstable plant over a long horizon the
        // antisymmetric part grows with the open loop before the gain catches it (the cart-pole
        // settled for 10 s ended with P 27 % asymmetric and its gain off by 2×, moved by an ulp
        // anywhere in the solver). Averaging with the transpose keeps the solve on symmetric P.
        for j in 0..n {
            for i in j + 1..n {
                let mean = 0.5 * (out[(i, j)] + out[(j, i)]);
                out[(i, j)] = mean;
                out[(j, i)] = mean;
            }
        }
    }
}

/// The optimal time-varying feedback u = K(t)x and its expected cost J* = tr P(0).
#[derive(Debug, Clone)]
pub struct RiccatiOptimum {
    horizon: f64,
    n: usize,
    /// R⁻¹Bᵀ of the model the gain was computed for.
    r_inv_bt: DMatrix<f64>,
    dense: DenseTrajectory,
    /// P(0), the optimal cost-to-go matrix at t = 0.
    pub p0: DMatrix<f64>,
    /// J* = E[x0ᵀP(0)x0] = tr P(0) for x0 ~ N(0, I).
    pub cost: f64,
}

impl RiccatiOptimum {
    /// Solves the Riccati equation of `task` (rtol 1e-10).
    pub fn solve(task: &LqrTask) -> Result<Self> {
        Self::solve_with(task, &SolveOptions::dopri5_at(Tolerances::OPTIMUM))
    }

    /// Solves the Riccati equation of `task` with the given solver.
    pub fn solve_with(task: &LqrTask, opts: &SolveOptions) -> Result<Self> {
        let n = task.n();
        let r_inv = task.r.clone().try_inverse().ok_or(CoreError::Singular { what: "r" })?;
        let r_inv_bt = &r_inv * task.b.transpose();
        let mut sys = RiccatiOde { task, r_inv };
        let mut y = vec![0.0; n * n];
        let mut dense = DenseTrajectory::new(n * n);
        integrate(&mut sys, opts, 0.0, task.horizon, &mut y, &mut dense)?;
        let p0 = DMatrix::from_column_slice(n, n, &y);
        Ok(Self { horizon: task.horizon, n, r_inv_bt, dense, cost: p0.trace(), p0 })
    }

    /// Writes K(t) = −R⁻¹BᵀP(t) into `k` (m×n), using `p_scratch` (n² entries).
    pub fn gain_into(&self, t: f64, p_scratch: &mut [f64], k: &mut DMatrix<f64>) {
        self.dense.eval(self.horizon - t, p_scratch);
        let p = DMatrixView::from_slice(p_scratch, self.n, self.n);
        k.gemm(-1.0, &self.r_inv_bt, &p, 0.0);
    }

    /// K(t) = −R⁻¹BᵀP(t).
    pub fn gain(&self, t: f64) -> DMatrix<f64> {
        let mut p = vec![0.0; self.n * self.n];
        let mut k = DMatrix::zeros(self.r_inv_bt.nrows(), self.n);
        self.gain_into(t, &mut p, &mut k);
        k
    }
}

/// The certainty-equivalent controller: the Riccati gain of a *model*, applied to the true task.
#[derive(Debug, Clone)]
pub struct CertaintyEquivalentGain {
    /// The Riccati solution of the model.
    pub model_optimum: RiccatiOptimum,
}

/// −Ṗ = A_clᵀP + PA_cl + Q + KᵀRK for a time-varying gain K(t), in reversed time.
struct GainCostOde<'a> {
    task: &'a LqrTask,
    gain: &'a mut dyn FnMut(f64, &mut DMatrix<f64>),
    k: DMatrix<f64>,
    a_cl: DMatrix<f64>,
}

impl OdeSystem for GainCostOde<'_> {
    fn dim(&self) -> usize {
        self.task.n() * self.task.n()
    }

    fn rhs(&mut self, s: f64, y: &[f64], dydt: &mut [f64]) {
        let n = self.task.n();
        (self.gain)(self.task.horizon - s, &mut self.k);
        self.a_cl.copy_from(&self.task.a);
        self.a_cl.gemm(1.0, &self.task.b, &self.k, 1.0);
        let p = DMatrixView::from_slice(y, n, n);
        let rk = &self.task.r * &self.k;
        let mut out = DMatrixViewMut::from_slice(dydt, n, n);
        out.copy_from(&self.task.q);
        kernels::gemm_tn(1.0, &self.k, &rk, 1.0, &mut out);
        kernels::gemm_tn(1.0, &self.a_cl, &p, 1.0, &mut out);
        kernels::gemm(1.0, &p, &self.a_cl, 1.0, &mut out);
    }
}

impl CertaintyEquivalentGain {
    /// Solves the Riccati equation of the model ẋ = Âx + B̂u with cost Q, R over [0, horizon].
    pub fn new(
        q: &DMatrix<f64>,
        r: &DMatrix<f64>,
        horizon: f64,
        a_hat: &DMatrix<f64>,
        b_hat: &DMatrix<f64>,
    ) -> Result<Self> {
        let model = LqrTask::new(a_hat.clone(), b_hat.clone(), q.clone(), r.clone(), horizon)?;
        Ok(Self {
            model_optimum: RiccatiOptimum::solve_with(&model, &SolveOptions::dopri5_at(Tolerances::EVALUATION))?,
        })
    }

    /// The expected cost on the true `task` of applying this gain continuously.
    pub fn true_cost(&self, task: &LqrTask) -> Result<f64> {
        let n = task.n();
        let mut p_model = vec![0.0; n * n];
        time_varying_gain_cost(task, &mut |t, k| self.model_optimum.gain_into(t, &mut p_model, k))
    }

    /// K(t) of the model.
    pub fn gain(&self, t: f64) -> DMatrix<f64> {
        self.model_optimum.gain(t)
    }
}

/// E[J] of u = K(t)x on the true `task`, x0 ~ N(0, I), from the Lyapunov differential equation;
/// `gain(t, k)` writes K(t) into k (m×n). +∞ if the closed loop diverges.
pub fn time_varying_gain_cost(task: &LqrTask, gain: &mut dyn FnMut(f64, &mut DMatrix<f64>)) -> Result<f64> {
    let n = task.n();
    let mut sys = GainCostOde { task, gain, k: DMatrix::zeros(task.m(), n), a_cl: DMatrix::zeros(n, n) };
    let mut y = vec![0.0; n * n];
    let mut opts = SolveOptions::dopri5_at(Tolerances::EVALUATION);
    if let crate::ode::StepControl::Adaptive(pi) = &mut opts.control {
        pi.max_steps = 20_000;
    }
    match integrate(&mut sys, &opts, 0.0, task.horizon, &mut y, &mut NoObserver) {
        Ok(_) => Ok(DMatrixView::from_slice(&y, n, n).trace()),
        Err(CoreError::Diverged { .. } | CoreError::StepSizeTooSmall { .. } | CoreError::MaxStepsExceeded { .. }) => {
            Ok(f64::INFINITY)
        }
        Err(e) => Err(e),
    }
}
