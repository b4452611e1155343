//! ∂J/∂φ through the closed-loop cost: Algorithm 3's gradient, two ways, and DT's BPTT.
//!
//! The augmented state is y = (X, c): the batch of states (columns) and each column's
//! accumulated cost, starting from (X0, 0) (the paper's y(0) formula is a typo). J is
//! `weight · Σ_b c_b(T)`.

mod adjoint;
mod backprop;
mod bptt;
mod closed_loop;
mod whitened;

pub use adjoint::AdjointGradient;
pub use backprop::BackpropGradient;
pub use bptt::DiscreteBptt;
pub use closed_loop::ClosedLoopCost;
pub use whitened::{WhitenedBasis, WhitenedProblem};

use crate::error::Result;
use crate::ode::SolveStats;
use nalgebra::DMatrix;

/// What one gradient evaluation cost and found.
#[derive(Debug, Default, Clone, Copy, PartialEq, serde::Serialize)]
pub struct GradientReport {
    /// J at the current parameters.
    pub cost: f64,
    /// Forward-solve statistics.
    pub forward: SolveStats,
    /// Backward (adjoint or tape) statistics.
    pub backward: SolveStats,
    /// Bytes stored between the forward and the backward pass (checkpoints or tape).
    pub stored_bytes: usize,
}

/// Something that computes J and ∂J/∂φ for a closed loop from initial states X0 over [0, T].
pub trait CostGradient {
    /// Writes ∂J/∂φ into `grad` (overwriting) and returns J with statistics.
    fn gradient(
        &mut self,
        closed: &mut ClosedLoopCost<'_>,
        x0: &DMatrix<f64>,
        horizon: f64,
        grad: &mut [f64],
    ) -> Result<GradientReport>;
}
