//! A dynamics model with its control held, as an ODE on the state alone: the filter's mean.

use nalgebra::{DMatrixView, DMatrixViewMut};

use crate::model::Dynamics;
use crate::ode::OdeSystem;

/// ẋ = f(x, u) of `model` with u held.
pub struct HeldModel<'a> {
    model: &'a dyn Dynamics,
    u: Vec<f64>,
    scratch: Vec<f64>,
}

impl<'a> HeldModel<'a> {
    /// `model` holding u = 0 until [`HeldModel::hold`].
    pub fn new(model: &'a dyn Dynamics) -> Self {
        Self { model, u: vec![0.0; model.m()], scratch: vec![0.0; model.scratch_len(1)] }
    }

    /// Holds `u` from now on.
    pub fn hold(&mut self, u: &[f64]) {
        self.u.copy_from_slice(u);
    }
}

impl OdeSystem for HeldModel<'_> {
    fn dim(&self) -> usize {
        self.model.n()
    }
    fn rhs(&mut self, _t: f64, y: &[f64], dydt: &mut [f64]) {
        let (n, m) = (self.model.n(), self.model.m());
        let x = DMatrixView::from_slice(y, n, 1);
        let u = DMatrixView::from_slice(&self.u, m, 1);
        self.model.forward(x, u, DMatrixViewMut::from_slice(dydt, n, 1), &mut self.scratch);
    }
}
