//! The augmented closed-loop system y' = (f_θ(X, π_φ(X)), g(X, π_φ(X))) and its VJP.

use nalgebra::{DMatrix, DMatrixView, DMatrixViewMut};

use crate::kernels;
use crate::model::Dynamics;
use crate::ode::OdeSystem;
use crate::policy::Policy;

/// The closed loop of a model and a policy with quadratic stage cost, on a batch of columns.
///
/// State layout: X (n×B, column-major) then B accumulated costs. All scratch is allocated
/// once here; `rhs` and `vjp` allocate nothing.
#[derive(Debug)]
pub struct ClosedLoopCost<'a> {
    model: &'a dyn Dynamics,
    policy: &'a dyn Policy,
    q: &'a DMatrix<f64>,
    r: &'a DMatrix<f64>,
    batch: usize,
    /// J = weight · Σ_b c_b.
    pub weight: f64,
    u: DMatrix<f64>,
    qx: DMatrix<f64>,
    ru: DMatrix<f64>,
    u_bar: DMatrix<f64>,
    scratch: Vec<f64>,
}

impl<'a> ClosedLoopCost<'a> {
    /// The closed loop for a batch of `batch` columns; `weight` scales the summed cost.
    pub fn new(
        model: &'a dyn Dynamics,
        policy: &'a dyn Policy,
        q: &'a DMatrix<f64>,
        r: &'a DMatrix<f64>,
        batch: usize,
        weight: f64,
    ) -> Self {
        let (n, m) = (model.n(), model.m());
        Self {
            model,
            policy,
            q,
            r,
            batch,
            weight,
            u: DMatrix::zeros(m, batch),
            qx: DMatrix::zeros(n, batch),
            ru: DMatrix::zeros(m, batch),
            u_bar: DMatrix::zeros(m, batch),
            scratch: vec![0.0; policy.scratch_len(batch)],
        }
    }

    /// State dimension n.
    pub fn n(&self) -> usize {
        self.model.n()
    }

    /// Batch size B.
    pub fn batch(&self) -> usize {
        self.batch
    }

    /// Number of policy parameters.
    pub fn n_params(&self) -> usize {
        self.policy.params().len()
    }

    /// The augmented initial state (X0, 0).
    pub fn initial_state(&self, x0: &DMatrix<f64>) -> Vec<f64> {
        let mut y = x0.as_slice().to_vec();
        y.resize(self.dim(), 0.0);
        y
    }

    /// J of an augmented state: weight · Σ_b c_b.
    pub fn cost(&self, y: &[f64]) -> f64 {
        self.weight * y[self.n() * self.batch..].iter().sum::<f64>()
    }

    /// Each column's accumulated cost.
    pub fn column_costs<'y>(&self, y: &'y [f64]) -> &'y [f64] {
        &y[self.n() * self.batch..]
    }

    /// The cotangent ∂J/∂y(T) = (0, weight·1).
    pub fn terminal_cotangent(&self) -> Vec<f64> {
        let nb = self.n() * self.batch;
        let mut a = vec![0.0; self.dim()];
        a[nb..].fill(self.weight);
        a
    }

    /// ȳ = (∂F/∂y)ᵀ·cot into `y_bar` (overwritten); (∂F/∂φ)ᵀ·cot added to `p_bar`.
    pub fn vjp(&mut self, y: &[f64], cot: &[f64], y_bar: &mut [f64], p_bar: &mut [f64]) {
        let (n, b) = (self.n(), self.batch);
        let nb = n * b;
        let x = DMatrixView::from_slice(&y[..nb], n, b);
        self.policy.forward(x, self.u.as_view_mut(), &mut self.scratch);
        let xdot_bar = DMatrixView::from_slice(&cot[..nb], n, b);
        let c_bar = &cot[nb..];
        let (x_bar_s, c_bar_out) = y_bar.split_at_mut(nb);
        c_bar_out.fill(0.0);
        let mut x_bar = DMatrixViewMut::from_slice(x_bar_s, n, b);
        // Stage cost: ∂g/∂x = 2Qx, ∂g/∂u = 2Ru, scaled by each column's cotangent.
        kernels::gemm(2.0, self.q, &x, 0.0, &mut x_bar);
        kernels::gemm(2.0, self.r, &self.u, 0.0, &mut self.u_bar);
        for (j, &cb) in c_bar.iter().enumerate() {
            x_bar.column_mut(j).scale_mut(cb);
            self.u_bar.column_mut(j).scale_mut(cb);
        }
        self.model.vjp(x, self.u.as_view(), xdot_bar, x_bar.as_view_mut(), self.u_bar.as_view_mut());
        self.policy.vjp(x, self.u_bar.as_view(), x_bar, p_bar, &mut self.scratch);
    }
}

impl OdeSystem for ClosedLoopCost<'_> {
    fn dim(&self) -> usize {
        (self.n() + 1) * self.batch
    }

    fn rhs(&mut self, _t: f64, y: &[f64], dydt: &mut [f64]) {
        let (n, b) = (self.n(), self.batch);
        let nb = n * b;
        let x = DMatrixView::from_slice(&y[..nb], n, b);
        self.policy.forward(x, self.u.as_view_mut(), &mut self.scratch);
        let (dx, dc) = dydt.split_at_mut(nb);
        self.model.forward(x, self.u.as_view(), DMatrixViewMut::from_slice(dx, n, b));
        kernels::gemm(1.0, self.q, &x, 0.0, &mut self.qx);
        kernels::gemm(1.0, self.r, &self.u, 0.0, &mut self.ru);
        for (j, c) in dc.iter_mut().enumerate() {
            *c = x.column(j).dot(&self.qx.column(j)) + self.u.column(j).dot(&self.ru.column(j));
        }
    }
}
