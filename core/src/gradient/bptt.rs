//! The discrete-time baseline's gradient: backpropagation through H steps of a one-step model.

use nalgebra::DMatrix;

use super::{ClosedLoopCost, CostGradient, GradientReport};
use crate::error::{CoreError, Result};
use crate::ode::OdeSystem;

/// J = Σ_{k<H} g(x_k, π(x_k))·dt with x_{k+1} = F̂x_k + Ĝu_k (the closed loop's "dynamics" is the
/// one-step map), differentiated by BPTT. Its tape grows with H = round(T/dt).
#[derive(Debug, Clone)]
pub struct DiscreteBptt {
    /// The model's time step dt.
    pub dt: f64,
    tape: Vec<f64>,
}

impl DiscreteBptt {
    /// BPTT over steps of length `dt`.
    pub fn new(dt: f64) -> Result<Self> {
        crate::error::positive("dt", dt)?;
        Ok(Self { dt, tape: Vec::new() })
    }

    /// H = round(T/dt), at least 1.
    pub fn steps(&self, horizon: f64) -> usize {
        ((horizon / self.dt).round() as usize).max(1)
    }
}

impl CostGradient for DiscreteBptt {
    fn gradient(
        &mut self,
        closed: &mut ClosedLoopCost<'_>,
        x0: &DMatrix<f64>,
        horizon: f64,
        grad: &mut [f64],
    ) -> Result<GradientReport> {
        let dim = closed.dim();
        let nb = closed.n() * closed.batch();
        if grad.len() != closed.n_params() {
            return Err(CoreError::InvalidDimension { field: "grad", reason: "wrong length".into() });
        }
        let steps = self.steps(horizon);
        let dt = self.dt;
        self.tape.clear();
        self.tape.reserve(steps * dim);
        let mut y = closed.initial_state(x0);
        let mut f = vec![0.0; dim];
        for k in 0..steps {
            self.tape.extend_from_slice(&y);
            closed.rhs(k as f64 * dt, &y, &mut f);
            // x_{k+1} = model(x_k, u_k); c += g·dt
            y[..nb].copy_from_slice(&f[..nb]);
            for (c, g) in y[nb..].iter_mut().zip(&f[nb..]) {
                *c += dt * g;
            }
            if !y.iter().all(|v| v.is_finite()) {
                return Err(CoreError::Diverged { t: (k + 1) as f64 * dt });
            }
        }
        let cost = closed.cost(&y);
        grad.fill(0.0);
        let mut y_bar = closed.terminal_cotangent();
        let mut cot = vec![0.0; dim];
        let mut prev_bar = vec![0.0; dim];
        for k in (0..steps).rev() {
            cot[..nb].copy_from_slice(&y_bar[..nb]);
            for (c, yb) in cot[nb..].iter_mut().zip(&y_bar[nb..]) {
                *c = dt * yb;
            }
            closed.vjp(k as f64 * dt, &self.tape[k * dim..(k + 1) * dim], &cot, &mut prev_bar, grad);
            // The cost entries pass through unchanged (c_{k+1} = c_k + …).
            let (px, pc) = prev_bar.split_at(nb);
            y_bar[..nb].copy_from_slice(px);
            for (yb, p) in y_bar[nb..].iter_mut().zip(pc) {
                *yb += p;
            }
        }
        let stats = crate::ode::SolveStats { accepted: steps, rejected: 0, rhs_evals: steps };
        Ok(GradientReport { cost, forward: stats, backward: stats, stored_bytes: 8 * self.tape.len() })
    }
}
