//! The affine model y = Wx·x + Wu·u + w0, used as ẋ (continuous) or as x_{k+1} (discrete).

use nalgebra::{DMatrix, DMatrixView, DMatrixViewMut, DVector};

/// A differentiable map (X, U) → Y on batches (columns): a dynamics model.
pub trait Dynamics: Send + Sync + std::fmt::Debug {
    /// State dimension n.
    fn n(&self) -> usize;
    /// Control dimension m.
    fn m(&self) -> usize;
    /// Writes Y = f(X, U).
    fn forward(&self, x: DMatrixView<f64>, u: DMatrixView<f64>, y: DMatrixViewMut<f64>);
    /// Adds (∂f/∂X)ᵀȲ to `x_bar` and (∂f/∂U)ᵀȲ to `u_bar`.
    fn vjp(
        &self,
        x: DMatrixView<f64>,
        u: DMatrixView<f64>,
        y_bar: DMatrixView<f64>,
        x_bar: DMatrixViewMut<f64>,
        u_bar: DMatrixViewMut<f64>,
    );
}

/// y = Wx·x + Wu·u + w0.
#[derive(Debug, Clone, PartialEq)]
pub struct AffineModel {
    /// State weight (n×n): Â, or F for a one-step model.
    pub wx: DMatrix<f64>,
    /// Input weight (n×m): B̂, or G.
    pub wu: DMatrix<f64>,
    /// Bias (n).
    pub bias: DVector<f64>,
}

impl AffineModel {
    /// The model with no bias.
    pub fn new(wx: DMatrix<f64>, wu: DMatrix<f64>) -> Self {
        let n = wx.nrows();
        Self { wx, wu, bias: DVector::zeros(n) }
    }
}

impl Dynamics for AffineModel {
    fn n(&self) -> usize {
        self.wx.nrows()
    }

    fn m(&self) -> usize {
        self.wu.ncols()
    }

    fn forward(&self, x: DMatrixView<f64>, u: DMatrixView<f64>, mut y: DMatrixViewMut<f64>) {
        y.gemm(1.0, &self.wx, &x, 0.0);
        y.gemm(1.0, &self.wu, &u, 1.0);
        for mut col in y.column_iter_mut() {
            col += &self.bias;
        }
    }

    fn vjp(
        &self,
        _x: DMatrixView<f64>,
        _u: DMatrixView<f64>,
        y_bar: DMatrixView<f64>,
        mut x_bar: DMatrixViewMut<f64>,
        mut u_bar: DMatrixViewMut<f64>,
    ) {
        x_bar.gemm_tr(1.0, &self.wx, &y_bar, 1.0);
        u_bar.gemm_tr(1.0, &self.wu, &y_bar, 1.0);
    }
}
