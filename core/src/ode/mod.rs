//! Explicit Runge–Kutta ODE solving: tableaus, step-size control, dense output.
//!
//! The pieces are separate and combined by the caller, as in diffrax: a [`Tableau`]
//! (Dopri5, RK4), a [`StepControl`] (PI-adaptive or fixed), and a [`StepObserver`]
//! that sees every accepted step (dense output, a backprop tape, or nothing).

mod combination;
mod control;
mod dense;
mod error_norm;
mod observer;
mod solver;
mod tableau;
mod tolerances;

pub(crate) use combination::{axpy, combine};
pub use control::{PiController, StepControl};
pub use dense::DenseTrajectory;
pub(crate) use error_norm::scaled_squares;
pub use observer::{NoObserver, StepObserver};
pub use solver::{integrate, integrate_in, SolveBuffers, SolveOptions, SolveStats};
pub use tableau::{Tableau, DOPRI5, RK4};
pub use tolerances::Tolerances;

/// A first-order system y' = F(t, y) on a flat state vector.
///
/// `rhs` takes `&mut self` so implementations keep their scratch buffers and allocate
/// nothing per call: it runs in the innermost loop of every solve.
pub trait OdeSystem {
    /// The length of the state vector.
    fn dim(&self) -> usize;
    /// Writes F(t, y) into `dydt` (same length as `y`).
    fn rhs(&mut self, t: f64, y: &[f64], dydt: &mut [f64]);
    /// How many leading components of `y` [`OdeSystem::rhs`] reads; the rest are quadratures
    /// (a running cost, an adjoint's parameter gradient), integrated but never fed back.
    ///
    /// The solver then skips them in the stage sums no right-hand side but the new state
    /// reads: on the (64, 8) adjoint they are half its state.
    fn rhs_reads(&self) -> usize {
        self.dim()
    }
}
