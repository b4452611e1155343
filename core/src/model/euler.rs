//! One explicit Euler step of a model of ẋ as a one-step map: what DT-Euler plans with.

use nalgebra::{DMatrix, DMatrixView, DMatrixViewMut};

use super::Dynamics;

/// x_{k+1} = x_k + dt·f(x_k, u_k). Its linear part is (I + dt·Â, dt·B̂).
#[derive(Debug)]
pub struct EulerStep<'a> {
    inner: &'a dyn Dynamics,
    dt: f64,
    linear: Option<(DMatrix<f64>, DMatrix<f64>)>,
}

impl<'a> EulerStep<'a> {
    /// Euler steps of `dt` of the model `inner`.
    pub fn new(inner: &'a dyn Dynamics, dt: f64) -> Self {
        let linear = inner.linear_part().map(|(a, b)| (DMatrix::identity(a.nrows(), a.ncols()) + a * dt, b * dt));
        Self { inner, dt, linear }
    }
}

impl Dynamics for EulerStep<'_> {
    fn n(&self) -> usize {
        self.inner.n()
    }
    fn m(&self) -> usize {
        self.inner.m()
    }
    fn linear_part(&self) -> Option<(&DMatrix<f64>, &DMatrix<f64>)> {
        self.linear.as_ref().map(|(f, g)| (f, g))
    }
    fn scratch_len(&self, batch: usize) -> usize {
        self.inner.scratch_len(batch)
    }
    fn forward(&self, x: DMatrixView<f64>, u: DMatrixView<f64>, mut y: DMatrixViewMut<f64>, scratch: &mut [f64]) {
        self.inner.forward(x, u, y.as_view_mut(), scratch);
        y *= self.dt;
        y += x;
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
        // x̄ += ȳ + dt·(∂f/∂x)ᵀȳ, ū += dt·(∂f/∂u)ᵀȳ; the inner VJP accumulates and is linear in
        // ȳ, so scale what is there by 1/dt, add, and scale back.
        x_bar /= self.dt;
        u_bar /= self.dt;
        self.inner.vjp(x, u, y_bar, x_bar.as_view_mut(), u_bar.as_view_mut(), scratch);
        x_bar *= self.dt;
        u_bar *= self.dt;
        x_bar += y_bar;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::AffineModel;

    #[test]
    fn the_euler_step_and_its_vjp_match_finite_differences() {
        let a = DMatrix::from_row_slice(2, 2, &[0.3, -1.2, 0.8, -0.4]);
        let b = DMatrix::from_row_slice(2, 1, &[0.5, -0.7]);
        let model = AffineModel::new(a.clone(), b.clone());
        let step = EulerStep::new(&model, 0.05);
        let (f, g) = step.linear_part().unwrap();
        assert!((f - (DMatrix::identity(2, 2) + &a * 0.05)).norm() < 1e-15 && (g - &b * 0.05).norm() < 1e-15);
        let x = DMatrix::from_column_slice(2, 1, &[0.4, -1.1]);
        let u = DMatrix::from_column_slice(1, 1, &[0.9]);
        let y_bar = DMatrix::from_column_slice(2, 1, &[1.3, -0.6]);
        let out = |x: &DMatrix<f64>, u: &DMatrix<f64>| {
            let mut y = DMatrix::zeros(2, 1);
            step.forward(x.as_view(), u.as_view(), y.as_view_mut(), &mut []);
            y.dot(&y_bar)
        };
        let (mut x_bar, mut u_bar) = (DMatrix::from_element(2, 1, 0.25), DMatrix::from_element(1, 1, -0.5));
        step.vjp(x.as_view(), u.as_view(), y_bar.as_view(), x_bar.as_view_mut(), u_bar.as_view_mut(), &mut []);
        let eps = 1e-6;
        for i in 0..2 {
            let (mut hi, mut lo) = (x.clone(), x.clone());
            hi[i] += eps;
            lo[i] -= eps;
            let fd = (out(&hi, &u) - out(&lo, &u)) / (2.0 * eps);
            assert!((x_bar[i] - 0.25 - fd).abs() < 1e-8, "x̄[{i}]: {} vs {fd}", x_bar[i] - 0.25);
        }
        let fd = (out(&x, &(&u + DMatrix::from_element(1, 1, eps)))
            - out(&x, &(&u - DMatrix::from_element(1, 1, eps))))
            / (2.0 * eps);
        assert!((u_bar[0] + 0.5 - fd).abs() < 1e-8, "ū: {} vs {fd}", u_bar[0] + 0.5);
    }
}
