//! Backpropagation through the accepted solver steps: the exact gradient of the numerical solution.

use nalgebra::DMatrix;

use super::{ClosedLoopCost, CostGradient, GradientReport};
use crate::error::{CoreError, Result};
use crate::ode::{integrate, OdeSystem, SolveOptions, SolveStats, StepObserver, Tableau};

/// Records each accepted step's start state and stage derivatives.
#[derive(Debug, Default, Clone)]
struct StageTape {
    dim: usize,
    stages: usize,
    t: Vec<f64>,
    h: Vec<f64>,
    y0: Vec<f64>,
    k: Vec<f64>,
}

impl StepObserver for StageTape {
    fn accept(&mut self, t: f64, h: f64, y0: &[f64], _y1: &[f64], k: &[Vec<f64>]) {
        self.t.push(t);
        self.h.push(h);
        self.y0.extend_from_slice(y0);
        for ki in k {
            self.k.extend_from_slice(ki);
        }
    }
}

impl StageTape {
    fn reset(&mut self, dim: usize, stages: usize) {
        self.dim = dim;
        self.stages = stages;
        self.t.clear();
        self.h.clear();
        self.y0.clear();
        self.k.clear();
    }

    fn bytes(&self) -> usize {
        8 * (self.t.len() + self.h.len() + self.y0.len() + self.k.len())
    }
}

/// Reverse-mode differentiation of the Runge–Kutta recursion, step sizes held fixed.
#[derive(Debug, Clone)]
pub struct BackpropGradient {
    /// The forward solver (any tableau, adaptive or fixed).
    pub opts: SolveOptions,
    tape: StageTape,
}

impl BackpropGradient {
    /// Backprop through solves made with `opts`.
    pub fn new(opts: SolveOptions) -> Self {
        Self { opts, tape: StageTape::default() }
    }
}

impl CostGradient for BackpropGradient {
    fn gradient(
        &mut self,
        closed: &mut ClosedLoopCost<'_>,
        x0: &DMatrix<f64>,
        horizon: f64,
        grad: &mut [f64],
    ) -> Result<GradientReport> {
        let dim = closed.dim();
        if grad.len() != closed.n_params() {
            return Err(CoreError::InvalidDimension { field: "grad", reason: "wrong length".into() });
        }
        let tab: &Tableau = self.opts.tableau;
        let s = tab.stages();
        self.tape.reset(dim, s);
        let mut y = closed.initial_state(x0);
        let forward = integrate(closed, &self.opts, 0.0, horizon, &mut y, &mut self.tape)?;
        let cost = closed.cost(&y);
        grad.fill(0.0);
        let mut y_bar = closed.terminal_cotangent();
        let mut stage_bar = vec![vec![0.0; dim]; s];
        let mut k_bar = vec![0.0; dim];
        let mut stage = vec![0.0; dim];
        let mut backward = SolveStats::default();
        for step in (0..self.tape.t.len()).rev() {
            let h = self.tape.h[step];
            let y0 = &self.tape.y0[step * dim..(step + 1) * dim];
            let k = &self.tape.k[step * s * dim..(step + 1) * s * dim];
            for i in (0..s).rev() {
                if !tab.stage_matters(i) {
                    stage_bar[i].fill(0.0);
                    continue;
                }
                // k̄_i = h b_i ȳ_{n+1} + Σ_{j>i} h a_ji Ȳ_j
                for (kb, yb) in k_bar.iter_mut().zip(&y_bar) {
                    *kb = h * tab.b[i] * yb;
                }
                for j in i + 1..s {
                    let a = tab.a[j].get(i).copied().unwrap_or(0.0);
                    if a != 0.0 {
                        crate::ode::axpy(h * a, &stage_bar[j], &mut k_bar);
                    }
                }
                // Y_i = y_n + h Σ_{j<i} a_ij k_j
                stage.copy_from_slice(y0);
                for (j, &a) in tab.a[i].iter().enumerate() {
                    if a != 0.0 {
                        crate::ode::axpy(h * a, &k[j * dim..(j + 1) * dim], &mut stage);
                    }
                }
                closed.vjp(self.tape.t[step] + tab.c[i] * h, &stage, &k_bar, &mut stage_bar[i], grad);
                backward.rhs_evals += 1;
            }
            for sb in &stage_bar {
                crate::ode::axpy(1.0, sb, &mut y_bar);
            }
            backward.accepted += 1;
        }
        Ok(GradientReport { cost, forward, backward, stored_bytes: self.tape.bytes() })
    }
}
