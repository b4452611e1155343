//! The best static linear gain for the horizon: the ceiling of a static linear policy.

use nalgebra::{DMatrix, DVector};

use super::{linear_policy_cost, LqrTask, RiccatiOptimum};
use crate::error::Result;
use crate::gradient::{AdjointGradient, ClosedLoopCost, CostGradient};
use crate::model::AffineModel;
use crate::ode::SolveOptions;
use crate::policy::{LinearPolicy, Policy};

/// argmin_K J(K) for u = Kx on [0, T], x0 ~ N(0, I).
#[derive(Debug, Clone)]
pub struct StaticOptimum {
    /// The best gain found.
    pub gain: DMatrix<f64>,
    /// Its closed-form (Van Loan) expected cost.
    pub cost: f64,
    /// L-BFGS iterations used.
    pub iterations: usize,
}

impl StaticOptimum {
    /// Minimises J(K) by L-BFGS from the Riccati gain K(0).
    ///
    /// E[x0ᵀPx0] = Σ_i e_iᵀPe_i for x0 ~ N(0, I), so the expected cost and its exact gradient
    /// come from one closed-loop solve with X0 = I and its adjoint: no sampling. The search
    /// tightens the solver's tolerance in stages as its steps shrink ([`STAGES`]: rtol 1e-6,
    /// 1e-8, then 1e-9 until an iteration improves by less than 1e-10; the same L-BFGS memory
    /// throughout): Dopri5's steps grow as rtol^(−1/5), so a loose iteration costs ≈ 4× less.
    pub fn solve(task: &LqrTask, riccati: &RiccatiOptimum) -> Result<Self> {
        Self::solve_in_stages(task, riccati, &STAGES)
    }

    /// [`StaticOptimum::solve`] through `stages`:
    /// how the bench times the staged search against one stage at the final tolerance.
    pub fn solve_in_stages(task: &LqrTask, riccati: &RiccatiOptimum, stages: &[Stage]) -> Result<Self> {
        let n = task.n();
        let model = AffineModel::new(task.a.clone(), task.b.clone());
        let x0 = DMatrix::identity(n, n);
        let mut adjoints: Vec<AdjointGradient> =
            stages.iter().map(|&(rtol, atol, _)| AdjointGradient::new(SolveOptions::dopri5(rtol, atol))).collect();
        let mut eval = |k: &[f64], grad: &mut [f64], stage: usize| -> Result<f64> {
            let mut policy = LinearPolicy::zeros(n, task.m(), false)?;
            policy.params_mut().copy_from_slice(k);
            let mut closed = ClosedLoopCost::new(&model, &policy, &task.q, &task.r, n, 1.0);
            Ok(adjoints[stage].gradient(&mut closed, &x0, task.horizon, grad)?.cost)
        };
        let (k, iterations) = lbfgs(riccati.gain(0.0).as_slice().to_vec(), &mut eval, 400, stages)?;
        let gain = DMatrix::from_column_slice(task.m(), n, &k);
        let cost = linear_policy_cost(task, &gain);
        Ok(Self { gain, cost, iterations })
    }
}

/// A stage of the search: the solver's rtol and atol, and the relative improvement of one
/// iteration below which the next stage begins (the last stage's: the search ends).
pub type Stage = (f64, f64, f64);

/// The plant's stages.
pub const STAGES: [Stage; 3] = [(1e-6, 1e-8, 1e-8), (1e-8, 1e-10, 1e-9), (1e-9, 1e-11, 1e-10)];

/// One stage at the final tolerance: the search before the stages.
pub const ONE_STAGE: [Stage; 1] = [(1e-9, 1e-11, 1e-10)];

/// Limited-memory BFGS with Armijo backtracking on `f(x, grad, stage)`, through `stages`;
/// returns the minimiser and iterations used.
fn lbfgs<F>(mut x: Vec<f64>, f: &mut F, max_iter: usize, stages: &[Stage]) -> Result<(Vec<f64>, usize)>
where
    F: FnMut(&[f64], &mut [f64], usize) -> Result<f64>,
{
    const MEMORY: usize = 10;
    let d = x.len();
    let mut g = vec![0.0; d];
    let mut stage = 0;
    let mut fx = f(&x, &mut g, stage)?;
    let mut history: Vec<(DVector<f64>, DVector<f64>, f64)> = Vec::new();
    let mut g_new = vec![0.0; d];
    for iter in 0..max_iter {
        // Two-loop recursion for the search direction −H g.
        let mut q = DVector::from_column_slice(&g);
        let mut alphas = Vec::with_capacity(history.len());
        for (s, y, rho) in history.iter().rev() {
            let a = rho * s.dot(&q);
            q.axpy(-a, y, 1.0);
            alphas.push(a);
        }
        if let Some((s, y, _)) = history.last() {
            q *= s.dot(y) / y.dot(y);
        }
        for ((s, y, rho), a) in history.iter().zip(alphas.iter().rev()) {
            let b = rho * y.dot(&q);
            q.axpy(a - b, s, 1.0);
        }
        let dir = -q;
        let gd = DVector::from_column_slice(&g).dot(&dir);
        let dir = if gd < 0.0 { dir } else { -DVector::from_column_slice(&g) };
        let gd = DVector::from_column_slice(&g).dot(&dir);
        let mut step = 1.0;
        let mut accepted = None;
        for _ in 0..40 {
            let trial: Vec<f64> = x.iter().zip(dir.iter()).map(|(xi, di)| xi + step * di).collect();
            if let Ok(ft) = f(&trial, &mut g_new, stage) {
                if ft.is_finite() && ft <= fx + 1e-4 * step * gd {
                    accepted = Some((trial, ft));
                    break;
                }
            }
            step *= 0.5;
        }
        let Some((x_new, f_new)) = accepted else { return Ok((x, iter)) };
        let s = DVector::from_iterator(d, x_new.iter().zip(&x).map(|(a, b)| a - b));
        let y = DVector::from_iterator(d, g_new.iter().zip(&g).map(|(a, b)| a - b));
        let sy = s.dot(&y);
        if sy > 1e-300 {
            history.push((s, y, 1.0 / sy));
            if history.len() > MEMORY {
                history.remove(0);
            }
        }
        let improvement = (fx - f_new) / fx.abs().max(1e-300);
        x = x_new;
        fx = f_new;
        g.copy_from_slice(&g_new);
        let gmax = g.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let converged = gmax < 1e-9 * fx.abs().max(1.0);
        if improvement < stages[stage].2 || converged {
            if stage + 1 == stages.len() {
                return Ok((x, iter + 1));
            }
            stage += 1;
            fx = f(&x, &mut g, stage)?;
        }
    }
    Ok((x, max_iter))
}
