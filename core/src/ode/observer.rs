//! Observers of accepted solver steps.

/// Sees every accepted step: its start, size, end state and all stage derivatives.
pub trait StepObserver {
    /// Called once per accepted step from `t` to `t + h`, `k[i]` being stage i's derivative.
    fn accept(&mut self, t: f64, h: f64, y0: &[f64], y1: &[f64], k: &[Vec<f64>]);
}

/// An observer that records nothing.
#[derive(Debug, Default, Clone, Copy)]
pub struct NoObserver;

impl StepObserver for NoObserver {
    fn accept(&mut self, _t: f64, _h: f64, _y0: &[f64], _y1: &[f64], _k: &[Vec<f64>]) {}
}
