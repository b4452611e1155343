//! A learned model's linearisation at a point, exact through its VJP: what certainty
//! equivalence plans with when the model is a neural network (the swing-up's CE baseline).

use nalgebra::DMatrix;

use super::Dynamics;

/// (A, B) = (∂f/∂x, ∂f/∂u) of `model` at (x, u): one VJP with the identity as Ȳ, so row i
/// of A is (∂f_i/∂x)ᵀ, exact for any model that has a VJP.
pub fn jacobians(model: &dyn Dynamics, x: &[f64], u: &[f64]) -> (DMatrix<f64>, DMatrix<f64>) {
    let (n, m) = (model.n(), model.m());
    let xs = DMatrix::from_fn(n, n, |i, _| x[i]);
    let us = DMatrix::from_fn(m, n, |i, _| u[i]);
    let eye = DMatrix::<f64>::identity(n, n);
    let mut x_bar = DMatrix::zeros(n, n);
    let mut u_bar = DMatrix::zeros(m, n);
    let mut scratch = vec![0.0; model.scratch_len(n)];
    model.vjp(xs.as_view(), us.as_view(), eye.as_view(), x_bar.as_view_mut(), u_bar.as_view_mut(), &mut scratch);
    (x_bar.transpose(), u_bar.transpose())
}

/// The members' mean (A, B) at (x, u): the linearisation of the ensemble's mean model.
pub fn mean_jacobians(members: &[&dyn Dynamics], x: &[f64], u: &[f64]) -> (DMatrix<f64>, DMatrix<f64>) {
    let (n, m) = (x.len(), u.len());
    let (mut a, mut b) = (DMatrix::zeros(n, n), DMatrix::zeros(n, m));
    for member in members {
        let (am, bm) = jacobians(*member, x, u);
        a += am;
        b += bm;
    }
    let k = members.len().max(1) as f64;
    (a / k, b / k)
}
