//! The augmented closed-loop system y' = (f_θ(X, π_φ(X)), g(X, π_φ(X))) and its VJP.

use nalgebra::{DMatrix, DMatrixView, DMatrixViewMut, DVector};

use crate::cost::QuadraticCost;
use crate::kernels;
use crate::model::Dynamics;
use crate::ode::OdeSystem;
use crate::policy::{FusedStage, Policy};

/// The closed loop of a model and a policy with quadratic stage cost (angles by their chord),
/// on a batch of columns.
///
/// State layout: X (n×B, column-major) then B accumulated costs. All scratch is allocated
/// once here; `rhs` and `vjp` allocate nothing.
#[derive(Debug)]
pub struct ClosedLoopCost<'a> {
    model: &'a dyn Dynamics,
    policy: &'a dyn Policy,
    q: &'a DMatrix<f64>,
    /// Q is the identity (a whitened problem's): Q·e is e itself, no product.
    q_identity: bool,
    r: &'a DMatrix<f64>,
    set_point: Option<(&'a DVector<f64>, &'a DVector<f64>)>,
    /// The cost, where some coordinates are angles (their chords enter the cost).
    angles: Option<&'a QuadraticCost>,
    /// ∂e/∂x per entry of the batch, for the angles' chain rule.
    slope: DMatrix<f64>,
    batch: usize,
    /// J = weight · Σ_b c_b.
    pub weight: f64,
    u: DMatrix<f64>,
    dx: DMatrix<f64>,
    du: DMatrix<f64>,
    model_scratch: Vec<f64>,
    qx: DMatrix<f64>,
    ru: DMatrix<f64>,
    /// Each column's (u − u*)ᵀR(u − u*).
    input_costs: Vec<f64>,
    u_bar: DMatrix<f64>,
    scratch: Vec<f64>,
    /// The loop as one linear system, where the model is affine and the policy linear.
    affine: Option<AffineClosedLoop>,
}

/// Whether `q` is the identity.
fn is_identity(q: &DMatrix<f64>) -> bool {
    q.is_square()
        && q.column_iter().enumerate().all(|(j, col)| col.iter().enumerate().all(|(i, v)| *v == f64::from(i == j)))
}

/// An affine model under a linear policy is one linear system, ẋ = (A + BK)x + (Bk0 + b): its
/// right-hand side is one product where it was two (B·U was 3 % of a (64, 8) gradient). The VJP
/// keeps the model's and the policy's own, whose chain rule is the same derivative.
#[derive(Debug)]
struct AffineClosedLoop {
    /// A + BK.
    a: DMatrix<f64>,
    /// Bk0 + b.
    c: DVector<f64>,
    /// Whether c has a nonzero entry.
    biased: bool,
}

impl AffineClosedLoop {
    /// The system of `model` under `policy`, where both are affine.
    fn of(model: &dyn Dynamics, policy: &dyn Policy) -> Option<Self> {
        let affine = model.as_affine_model()?;
        let (k, k0) = policy.as_affine()?;
        let mut a = affine.wx().clone();
        kernels::gemm(1.0, affine.wu(), &k, 1.0, &mut a);
        let c = affine.wu() * k0 + affine.bias();
        let biased = c.iter().any(|v| *v != 0.0);
        Some(Self { a, c, biased })
    }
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
            q_identity: is_identity(q),
            r,
            set_point: None,
            angles: None,
            slope: DMatrix::zeros(0, 0),
            batch,
            weight,
            u: DMatrix::zeros(m, batch),
            dx: DMatrix::zeros(n, batch),
            du: DMatrix::zeros(m, batch),
            model_scratch: vec![0.0; model.scratch_len(batch)],
            qx: DMatrix::zeros(n, batch),
            ru: DMatrix::zeros(m, batch),
            input_costs: vec![0.0; batch],
            u_bar: DMatrix::zeros(m, batch),
            scratch: vec![0.0; policy.scratch_len(batch)],
            affine: AffineClosedLoop::of(model, policy),
        }
    }

    /// The loop of `cost`: g = (x − x*)ᵀQ(x − x*) + (u − u*)ᵀR(u − u*).
    pub fn for_cost(
        model: &'a dyn Dynamics,
        policy: &'a dyn Policy,
        cost: &'a QuadraticCost,
        batch: usize,
        weight: f64,
    ) -> Self {
        let mut closed = Self::new(model, policy, &cost.q, &cost.r, batch, weight);
        if cost.x_star.iter().chain(cost.u_star.iter()).any(|v| *v != 0.0) {
            closed.set_point = Some((&cost.x_star, &cost.u_star));
        }
        if cost.periodic.iter().any(|p| *p) {
            closed.angles = Some(cost);
            closed.slope = DMatrix::zeros(cost.n(), batch);
        }
        closed
    }

    /// X − x* and U − u* into the scratch (the cost's arguments; an angle's chord), and with
    /// `slopes` the chords' derivatives (the VJP's; the right-hand side needs none). `du`
    /// holds U on entry.
    fn deviations(&mut self, x: &DMatrixView<f64>, slopes: bool) {
        self.dx.copy_from(x);
        if let Some((xs, us)) = self.set_point {
            for mut c in self.dx.column_iter_mut() {
                c -= xs;
            }
            for mut c in self.du.column_iter_mut() {
                c -= us;
            }
        }
        if let Some(cost) = self.angles {
            for (j, mut col) in self.dx.column_iter_mut().enumerate() {
                for (i, d) in col.iter_mut().enumerate() {
                    if slopes {
                        self.slope[(i, j)] = cost.deviation_slope(i, *d);
                    }
                    *d = cost.deviation(i, *d);
                }
            }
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
    pub fn vjp(&mut self, t: f64, y: &[f64], cot: &[f64], y_bar: &mut [f64], p_bar: &mut [f64]) {
        let (n, b) = (self.n(), self.batch);
        let nb = n * b;
        let x = DMatrixView::from_slice(&y[..nb], n, b);
        let xdot_bar = DMatrixView::from_slice(&cot[..nb], n, b);
        let c_bar = &cot[nb..];
        let (x_bar_s, c_bar_out) = y_bar.split_at_mut(nb);
        c_bar_out.fill(0.0);
        let x_bar = DMatrixViewMut::from_slice(x_bar_s, n, b);
        // The policy's buffers leave `self` for the call, so the pullback can borrow the rest.
        let mut u = std::mem::replace(&mut self.u, DMatrix::zeros(0, 0));
        let mut u_bar = std::mem::replace(&mut self.u_bar, DMatrix::zeros(0, 0));
        let mut scratch = std::mem::take(&mut self.scratch);
        let policy = self.policy;
        let mut pullback = |u: DMatrixView<f64>, mut u_bar: DMatrixViewMut<f64>, mut x_bar: DMatrixViewMut<f64>| {
            // Stage cost: ∂g/∂x = 2Q(x − x*), ∂g/∂u = 2R(u − u*), scaled by each column's cotangent.
            // At the origin without angles the deviations are x and u themselves: no copies.
            let plain = self.set_point.is_none() && self.angles.is_none();
            if !plain {
                self.du.copy_from(&u);
                self.deviations(&x, true);
            }
            let (e, v): (DMatrixView<f64>, DMatrixView<f64>) =
                if plain { (x, u) } else { (self.dx.as_view(), self.du.as_view()) };
            if self.q_identity {
                kernels::scaled_columns(2.0, &e, c_bar, &mut x_bar);
            } else {
                kernels::gemm(2.0, self.q, &e, 0.0, &mut x_bar);
            }
            kernels::gemm(2.0, self.r, &v, 0.0, &mut u_bar);
            if self.angles.is_some() {
                // ∂g/∂x = (∂e/∂x)ᵀ 2Qe, ∂e/∂x diagonal.
                x_bar.component_mul_assign(&self.slope);
            }
            if !self.q_identity {
                kernels::scale_columns(&mut x_bar, c_bar);
            }
            kernels::scale_columns(&mut u_bar, c_bar);
            self.model.vjp(x, u, xdot_bar, x_bar, u_bar, &mut self.model_scratch);
        };
        let stage = FusedStage { u: u.as_view_mut(), u_bar: u_bar.as_view_mut(), x_bar, p_bar };
        policy.forward_vjp(t, x, stage, &mut pullback, &mut scratch);
        (self.u, self.u_bar, self.scratch) = (u, u_bar, scratch);
    }
}

impl OdeSystem for ClosedLoopCost<'_> {
    fn dim(&self) -> usize {
        (self.n() + 1) * self.batch
    }

    fn rhs_reads(&self) -> usize {
        // X; the accumulated costs are quadratures.
        self.n() * self.batch
    }

    fn rhs(&mut self, t: f64, y: &[f64], dydt: &mut [f64]) {
        let (n, b) = (self.n(), self.batch);
        let nb = n * b;
        let x = DMatrixView::from_slice(&y[..nb], n, b);
        self.policy.forward(t, x, self.u.as_view_mut(), &mut self.scratch);
        let (dx, dc) = dydt.split_at_mut(nb);
        let mut xdot = DMatrixViewMut::from_slice(dx, n, b);
        match &self.affine {
            Some(closed) => {
                kernels::gemm(1.0, &closed.a, &x, 0.0, &mut xdot);
                if closed.biased {
                    for mut col in xdot.column_iter_mut() {
                        col += &closed.c;
                    }
                }
            }
            None => self.model.forward(x, self.u.as_view(), xdot, &mut self.model_scratch),
        }
        let plain = self.set_point.is_none() && self.angles.is_none();
        if !plain {
            self.du.copy_from(&self.u);
            self.deviations(&x, false);
        }
        let (e, v): (DMatrixView<f64>, DMatrixView<f64>) =
            if plain { (x, self.u.as_view()) } else { (self.dx.as_view(), self.du.as_view()) };
        kernels::gemm(1.0, self.r, &v, 0.0, &mut self.ru);
        if self.q_identity {
            kernels::column_dots(&e, &e, dc);
        } else {
            kernels::gemm(1.0, self.q, &e, 0.0, &mut self.qx);
            kernels::column_dots(&e, &self.qx, dc);
        }
        kernels::column_dots(&v, &self.ru, &mut self.input_costs);
        for (c, input) in dc.iter_mut().zip(&self.input_costs) {
            *c += input;
        }
    }
}
