//! The affine model y = Wx·x + Wu·u + w0, used as ẋ (continuous) or as x_{k+1} (discrete).

use nalgebra::{DMatrix, DMatrixView, DMatrixViewMut, DVector};

use crate::kernels;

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
///
/// The transposes are kept alongside so the VJP (Wxᵀ·Ȳ, in every adjoint right-hand side)
/// is a plain product on a constant matrix.
#[derive(Debug, Clone, PartialEq)]
pub struct AffineModel {
    wx: DMatrix<f64>,
    wu: DMatrix<f64>,
    bias: DVector<f64>,
    wx_t: DMatrix<f64>,
    wu_t: DMatrix<f64>,
}

impl AffineModel {
    /// The model with no bias.
    pub fn new(wx: DMatrix<f64>, wu: DMatrix<f64>) -> Self {
        let n = wx.nrows();
        Self::with_bias(wx, wu, DVector::zeros(n))
    }

    /// The model with a bias w0.
    pub fn with_bias(wx: DMatrix<f64>, wu: DMatrix<f64>, bias: DVector<f64>) -> Self {
        let (wx_t, wu_t) = (wx.transpose(), wu.transpose());
        Self { wx, wu, bias, wx_t, wu_t }
    }

    /// State weight (n×n): Â, or F for a one-step model.
    pub fn wx(&self) -> &DMatrix<f64> {
        &self.wx
    }

    /// Input weight (n×m): B̂, or G.
    pub fn wu(&self) -> &DMatrix<f64> {
        &self.wu
    }

    /// Bias (n).
    pub fn bias(&self) -> &DVector<f64> {
        &self.bias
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
        kernels::gemm(1.0, &self.wx, &x, 0.0, &mut y);
        kernels::gemm(1.0, &self.wu, &u, 1.0, &mut y);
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
        kernels::gemm(1.0, &self.wx_t, &y_bar, 1.0, &mut x_bar);
        kernels::gemm(1.0, &self.wu_t, &y_bar, 1.0, &mut u_bar);
    }
}
