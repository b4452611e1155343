//! Parameterised policies u = π_φ(x) with hand-written vector–Jacobian products.
//!
//! Batches are the columns of a matrix. Nothing here allocates per call: these run inside
//! every ODE right-hand side; scratch space is passed in by the caller.

mod law;
mod linear;
mod mlp;
mod time_varying;

pub use law::ControlLaw;
pub use linear::LinearPolicy;
pub use mlp::MlpPolicy;
pub use time_varying::TvLinearPolicy;

use nalgebra::{DMatrixView, DMatrixViewMut};

/// What [`Policy::forward_vjp`] calls between its passes: given U, write Ū and add to X̄.
pub type Pullback<'f> = dyn FnMut(DMatrixView<f64>, DMatrixViewMut<f64>, DMatrixViewMut<f64>) + 'f;

/// The outputs of one fused [`Policy::forward_vjp`] stage: U and Ū are written (Ū by the
/// pullback), X̄ and φ̄ are added to.
#[derive(Debug)]
pub struct FusedStage<'a> {
    /// U = π(t, X), m×B.
    pub u: DMatrixViewMut<'a, f64>,
    /// Ū = ∂L/∂U, m×B, as the pullback writes it.
    pub u_bar: DMatrixViewMut<'a, f64>,
    /// X̄, n×B: what flows to X.
    pub x_bar: DMatrixViewMut<'a, f64>,
    /// φ̄: what flows to the parameters.
    pub p_bar: &'a mut [f64],
}

/// A differentiable state-feedback policy acting on a batch of states (columns).
pub trait Policy: Send + Sync + std::fmt::Debug {
    /// State dimension n.
    fn n_inputs(&self) -> usize;
    /// Control dimension m.
    fn n_outputs(&self) -> usize;
    /// The flat parameter vector φ.
    fn params(&self) -> &[f64];
    /// The flat parameter vector φ, mutable.
    fn params_mut(&mut self) -> &mut [f64];
    /// Scratch entries `forward` and `vjp` need for a batch of `batch` columns.
    fn scratch_len(&self, batch: usize) -> usize;
    /// Writes U = π(t, X) (m×B) for states X (n×B) at time t (most policies ignore t).
    fn forward(&self, t: f64, x: DMatrixView<f64>, u: DMatrixViewMut<f64>, scratch: &mut [f64]);
    /// Given Ū = ∂L/∂U at time t, adds (∂U/∂X)ᵀŪ to `x_bar` and (∂U/∂φ)ᵀŪ to `p_bar`.
    fn vjp(
        &self,
        t: f64,
        x: DMatrixView<f64>,
        u_bar: DMatrixView<f64>,
        x_bar: DMatrixViewMut<f64>,
        p_bar: &mut [f64],
        scratch: &mut [f64],
    );
    /// `forward`, then `pullback` (given U, it writes Ū and adds to X̄ what flows to X around
    /// the policy), then `vjp` with that Ū, in one call: the adjoint needs all three at every
    /// stage, and a network can keep its forward pass for the backward one instead of
    /// recomputing it. Same results as the three calls.
    fn forward_vjp(
        &self,
        t: f64,
        x: DMatrixView<f64>,
        stage: FusedStage<'_>,
        pullback: &mut Pullback<'_>,
        scratch: &mut [f64],
    ) {
        let FusedStage { mut u, mut u_bar, mut x_bar, p_bar } = stage;
        self.forward(t, x, u.as_view_mut(), scratch);
        pullback(u.as_view(), u_bar.as_view_mut(), x_bar.as_view_mut());
        self.vjp(t, x, u_bar.as_view(), x_bar, p_bar, scratch);
    }
    /// A boxed copy (policies are published and swapped as values).
    fn clone_box(&self) -> Box<dyn Policy>;
    /// The linear gain and bias if this policy is affine in x (enables closed-form evaluation).
    fn as_affine(&self) -> Option<(nalgebra::DMatrix<f64>, nalgebra::DVector<f64>)> {
        None
    }
    /// The network, if it is an [`MlpPolicy`] (its wire form names its inputs and bounds).
    fn as_mlp(&self) -> Option<&MlpPolicy> {
        None
    }
    /// Its knots and gains if it is a gain piecewise-linear in time, u = K(t)x.
    fn as_time_varying(&self) -> Option<(Vec<f64>, Vec<nalgebra::DMatrix<f64>>)> {
        None
    }
}

impl Clone for Box<dyn Policy> {
    fn clone(&self) -> Self {
        self.clone_box()
    }
}

/// Adds the row sums of `m` (rows×B) to `out`.
pub(crate) fn add_row_sums<S: nalgebra::Storage<f64, nalgebra::Dyn, nalgebra::Dyn>>(
    m: &nalgebra::Matrix<f64, nalgebra::Dyn, nalgebra::Dyn, S>,
    out: &mut [f64],
) {
    // Column slices when contiguous: nalgebra's strided view iterators do not vectorise, and
    // this runs on every backward stage of the adjoint.
    match crate::kernels::contiguous(m) {
        Some((values, rows, _)) if rows > 0 => {
            for col in values.chunks_exact(rows) {
                out.iter_mut().zip(col).for_each(|(o, v)| *o += v);
            }
        }
        _ => {
            for j in 0..m.ncols() {
                out.iter_mut().zip(m.column(j).iter()).for_each(|(o, v)| *o += v);
            }
        }
    }
}
