//! The continuous adjoint method (Chen et al. 2018) over a checkpointed forward trajectory.

use nalgebra::DMatrix;

use super::{ClosedLoopCost, CostGradient, GradientReport};
use crate::error::{CoreError, Result};
use crate::ode::{integrate_in, DenseTrajectory, NoObserver, OdeSystem, SolveBuffers, SolveOptions, StepControl};

/// ∂J/∂φ from the adjoint ODE a' = −aᵀ∂F/∂y, g' = −aᵀ∂F/∂φ solved backwards from a(T) = ∂J/∂y(T).
///
/// The forward state is never re-integrated backwards (unstable for stable systems): it is
/// read from the forward solve's dense output, whose size depends on the adaptive steps only.
#[derive(Debug, Clone)]
pub struct AdjointGradient {
    /// Solver for the forward pass (must be Dopri5: its dense output is the checkpoint store).
    pub forward: SolveOptions,
    /// Solver for the backward pass.
    pub backward: SolveOptions,
    /// Control the backward step on the adjoint state only, not on the gradient quadrature
    /// (Kidger, Chen & Lyons 2021, "Hey, that's not an ODE"): fewer steps, same accuracy of a.
    pub seminorm: bool,
    dense: DenseTrajectory,
    /// Each pass's solver buffers and the backward pass's forward state, kept between
    /// gradients (an (8, 8) gradient allocated 30 buffers before).
    buffers: [SolveBuffers; 2],
    forward_state: Vec<f64>,
}

impl AdjointGradient {
    /// The adjoint with the same solver forwards and backwards.
    pub fn new(opts: SolveOptions) -> Self {
        Self {
            forward: opts,
            backward: opts,
            seminorm: true,
            dense: DenseTrajectory::default(),
            buffers: Default::default(),
            forward_state: Vec::new(),
        }
    }

    /// The checkpoint store of the last forward pass.
    pub fn trajectory(&self) -> &DenseTrajectory {
        &self.dense
    }
}

/// The adjoint system in reversed time s = T − t: z = (a, ∫ aᵀ∂F/∂φ).
struct AdjointOde<'c, 'a> {
    closed: &'c mut ClosedLoopCost<'a>,
    forward: &'c DenseTrajectory,
    horizon: f64,
    y: &'c mut [f64],
    /// The time `y` was interpolated at: Dopri5's last two stages share one (c = 1), so every
    /// backward step would interpolate the same state twice.
    y_at: f64,
    ny: usize,
    np: usize,
}

impl OdeSystem for AdjointOde<'_, '_> {
    fn dim(&self) -> usize {
        self.ny + self.np
    }

    fn rhs_reads(&self) -> usize {
        // The VJP reads the cotangent a, never the gradient's quadrature.
        self.ny
    }

    fn rhs(&mut self, s: f64, z: &[f64], dz: &mut [f64]) {
        let t = self.horizon - s;
        if t != self.y_at {
            self.forward.eval(t, self.y);
            self.y_at = t;
        }
        let (da, dg) = dz.split_at_mut(self.ny);
        dg.fill(0.0);
        self.closed.vjp(t, self.y, &z[..self.ny], da, dg);
    }
}

impl CostGradient for AdjointGradient {
    fn gradient(
        &mut self,
        closed: &mut ClosedLoopCost<'_>,
        x0: &DMatrix<f64>,
        horizon: f64,
        grad: &mut [f64],
    ) -> Result<GradientReport> {
        let ny = closed.dim();
        let np = closed.n_params();
        if grad.len() != np {
            return Err(CoreError::InvalidDimension { field: "grad", reason: format!("expected {np} entries") });
        }
        let mut y = closed.initial_state(x0);
        self.dense.reset(ny);
        let [forward_buffers, backward_buffers] = &mut self.buffers;
        let forward = integrate_in(forward_buffers, closed, &self.forward, 0.0, horizon, &mut y, &mut self.dense)?;
        if !self.dense.is_complete() {
            return Err(CoreError::InvalidParameter {
                field: "adjoint forward solver",
                value: f64::NAN,
                reason: "needs Dopri5 (its dense output is the checkpoint store)",
            });
        }
        let cost = closed.cost(&y);
        let mut z = closed.terminal_cotangent();
        z.resize(ny + np, 0.0);
        self.forward_state.resize(ny, 0.0);
        let mut sys =
            AdjointOde { closed, forward: &self.dense, horizon, y: &mut self.forward_state, y_at: f64::NAN, ny, np };
        let mut backward_opts = self.backward;
        if let StepControl::Adaptive(pi) = &mut backward_opts.control {
            if self.seminorm {
                pi.norm_components = Some(ny);
            }
        }
        let backward = integrate_in(backward_buffers, &mut sys, &backward_opts, 0.0, horizon, &mut z, &mut NoObserver)?;
        grad.copy_from_slice(&z[ny..]);
        Ok(GradientReport { cost, forward, backward, stored_bytes: self.dense.bytes() })
    }
}
