//! A plant's true vector field as a differentiable [`Dynamics`]: what the reference policy is
//! trained on, through the same adjoint as a learner's model.
//!
//! The plants state f alone (their equations, once); the vector–Jacobian product takes central
//! differences per column (2(n + m) evaluations, relative error ≈ 1e-10 at these scales), far
//! below the solver's tolerance and cheap for the small n of a swing-up.

use std::sync::Arc;

use nalgebra::{DMatrixView, DMatrixViewMut};

use super::VectorField;
use crate::model::Dynamics;

/// ẋ = f(x, u) of a plant, batched, with a finite-difference VJP.
#[derive(Debug, Clone)]
pub struct FieldDynamics {
    field: Arc<dyn VectorField>,
}

impl FieldDynamics {
    /// The dynamics of `field`.
    pub fn new(field: Arc<dyn VectorField>) -> Self {
        Self { field }
    }
}

/// The central-difference step for a coordinate of size `v`.
fn step(v: f64) -> f64 {
    1e-6 * v.abs().max(1.0)
}

impl Dynamics for FieldDynamics {
    fn n(&self) -> usize {
        self.field.n()
    }

    fn m(&self) -> usize {
        self.field.m()
    }

    fn scratch_len(&self, _batch: usize) -> usize {
        let (n, m) = (self.field.n(), self.field.m());
        2 * (n + m) + 2 * n
    }

    fn forward(&self, x: DMatrixView<f64>, u: DMatrixView<f64>, mut y: DMatrixViewMut<f64>, scratch: &mut [f64]) {
        let (n, m) = (self.field.n(), self.field.m());
        let (xb, rest) = scratch.split_at_mut(n);
        let (ub, rest) = rest.split_at_mut(m);
        let out = &mut rest[..n];
        for b in 0..x.ncols() {
            xb.iter_mut().zip(x.column(b).iter()).for_each(|(d, s)| *d = *s);
            ub.iter_mut().zip(u.column(b).iter()).for_each(|(d, s)| *d = *s);
            self.field.f(xb, ub, out);
            y.column_mut(b).iter_mut().zip(out.iter()).for_each(|(d, s)| *d = *s);
        }
    }

    fn vjp(
        &self,
        x: DMatrixView<f64>,
        u: DMatrixView<f64>,
        y_bar: DMatrixView<f64>,
        mut x_bar: DMatrixViewMut<f64>,
        mut u_bar: DMatrixViewMut<f64>,
        scratch: &mut [f64],
    ) {
        let (n, m) = (self.field.n(), self.field.m());
        let (z, rest) = scratch.split_at_mut(n + m);
        let (plus, rest) = rest.split_at_mut(n);
        let minus = &mut rest[..n];
        for b in 0..x.ncols() {
            for j in 0..n + m {
                z[..n].iter_mut().zip(x.column(b).iter()).for_each(|(d, s)| *d = *s);
                z[n..].iter_mut().zip(u.column(b).iter()).for_each(|(d, s)| *d = *s);
                let h = step(z[j]);
                z[j] += h;
                self.field.f(&z[..n], &z[n..], plus);
                z[j] -= 2.0 * h;
                self.field.f(&z[..n], &z[n..], minus);
                let slope: f64 = (0..n).map(|i| y_bar[(i, b)] * (plus[i] - minus[i])).sum::<f64>() / (2.0 * h);
                if j < n {
                    x_bar[(j, b)] += slope;
                } else {
                    u_bar[(j - n, b)] += slope;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::plants::{CartPole, Pendulum};
    use nalgebra::DMatrix;

    #[test]
    fn its_vjp_is_the_transposed_jacobian_of_the_cart_pole() {
        let dynamics = FieldDynamics::new(Arc::new(CartPole::default()));
        let x = DMatrix::from_column_slice(4, 2, &[0.1, -0.3, 2.5, 0.7, -0.4, 1.0, -1.2, -2.0]);
        let u = DMatrix::from_column_slice(1, 2, &[3.0, -1.5]);
        let y_bar = DMatrix::from_column_slice(4, 2, &[1.0, -0.5, 0.3, 2.0, 0.1, 0.2, -0.7, 0.4]);
        let mut scratch = vec![0.0; dynamics.scratch_len(2)];
        let (mut x_bar, mut u_bar) = (DMatrix::zeros(4, 2), DMatrix::zeros(1, 2));
        dynamics.vjp(x.as_view(), u.as_view(), y_bar.as_view(), x_bar.as_view_mut(), u_bar.as_view_mut(), &mut scratch);
        // Against a coarser difference of the batched forward (a different step and code path).
        let eps = 1e-4;
        let value = |x: &DMatrix<f64>, u: &DMatrix<f64>, scratch: &mut [f64]| {
            let mut y = DMatrix::zeros(4, 2);
            dynamics.forward(x.as_view(), u.as_view(), y.as_view_mut(), scratch);
            y.component_mul(&y_bar).sum()
        };
        for b in 0..2 {
            for j in 0..5 {
                let (mut xp, mut xm, mut up, mut um) = (x.clone(), x.clone(), u.clone(), u.clone());
                if j < 4 {
                    xp[(j, b)] += eps;
                    xm[(j, b)] -= eps;
                } else {
                    up[(0, b)] += eps;
                    um[(0, b)] -= eps;
                }
                let fd = (value(&xp, &up, &mut scratch) - value(&xm, &um, &mut scratch)) / (2.0 * eps);
                let got = if j < 4 { x_bar[(j, b)] } else { u_bar[(0, b)] };
                assert!((fd - got).abs() < 1e-6 * fd.abs().max(1.0), "({j}, {b}): {fd} vs {got}");
            }
        }
        let pendulum = FieldDynamics::new(Arc::new(Pendulum::default()));
        assert_eq!((pendulum.n(), pendulum.m()), (2, 1));
    }
}
