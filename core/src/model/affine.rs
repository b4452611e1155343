//! The affine model y = Wx·x + Wu·u + w0, used as ẋ (continuous) or as x_{k+1} (discrete).

use nalgebra::{DMatrix, DMatrixView, DMatrixViewMut, DVector};

use crate::kernels;

/// A differentiable map (X, U) → Y on batches (columns): a dynamics model.
pub trait Dynamics: Send + Sync + std::fmt::Debug {
    /// State dimension n.
    fn n(&self) -> usize;
    /// Control dimension m.
    fn m(&self) -> usize;
    /// (Wx, Wu) of the model's affine part, if it has one (its linearisation for stability checks).
    fn linear_part(&self) -> Option<(&DMatrix<f64>, &DMatrix<f64>)> {
        None
    }
    /// The model itself, if it is exactly affine (so its closed loop can be whitened).
    fn as_affine_model(&self) -> Option<&AffineModel> {
        None
    }
    /// Scratch entries `forward` and `vjp` need for a batch of `batch` columns.
    fn scratch_len(&self, _batch: usize) -> usize {
        0
    }
    /// Writes Y = f(X, U).
    fn forward(&self, x: DMatrixView<f64>, u: DMatrixView<f64>, y: DMatrixViewMut<f64>, scratch: &mut [f64]);
    /// Adds (∂f/∂X)ᵀȲ to `x_bar` and (∂f/∂U)ᵀȲ to `u_bar`.
    fn vjp(
        &self,
        x: DMatrixView<f64>,
        u: DMatrixView<f64>,
        y_bar: DMatrixView<f64>,
        x_bar: DMatrixViewMut<f64>,
        u_bar: DMatrixViewMut<f64>,
        scratch: &mut [f64],
    );
}

/// f(x, u) − σx: the model with extra damping σ ≥ 0. For a linear model and policy, its cost
/// is the cost of the original discounted by e^{−2σt}; annealing σ → 0 is the discount
/// homotopy that stabilises an unstable plant by policy gradient (Perdomo et al. 2021).
#[derive(Debug)]
pub struct DampedDynamics<'a> {
    /// The model.
    pub inner: &'a dyn Dynamics,
    /// The damping σ.
    pub sigma: f64,
}

impl Dynamics for DampedDynamics<'_> {
    fn n(&self) -> usize {
        self.inner.n()
    }
    fn m(&self) -> usize {
        self.inner.m()
    }
    fn scratch_len(&self, batch: usize) -> usize {
        self.inner.scratch_len(batch)
    }
    fn as_affine_model(&self) -> Option<&AffineModel> {
        // Undamped it is the inner model (the learner's whitened steps pass σ = 0 here).
        if self.sigma == 0.0 {
            self.inner.as_affine_model()
        } else {
            None
        }
    }
    fn forward(&self, x: DMatrixView<f64>, u: DMatrixView<f64>, mut y: DMatrixViewMut<f64>, scratch: &mut [f64]) {
        self.inner.forward(x, u, y.as_view_mut(), scratch);
        if self.sigma != 0.0 {
            for (v, xi) in y.iter_mut().zip(x.iter()) {
                *v -= self.sigma * xi;
            }
        }
    }
    fn vjp(
        &self,
        x: DMatrixView<f64>,
        u: DMatrixView<f64>,
        y_bar: DMatrixView<f64>,
        mut x_bar: DMatrixViewMut<f64>,
        u_bar: DMatrixViewMut<f64>,
        scratch: &mut [f64],
    ) {
        self.inner.vjp(x, u, y_bar, x_bar.as_view_mut(), u_bar, scratch);
        if self.sigma != 0.0 {
            for (v, yi) in x_bar.iter_mut().zip(y_bar.iter()) {
                *v -= self.sigma * yi;
            }
        }
    }
}

/// y = factor · f(x, u): a one-step model discounted (factor = e^{−σ·dt} < 1), the discrete
/// twin of [`DampedDynamics`].
#[derive(Debug)]
pub struct DiscountedStep<'a> {
    /// The one-step model.
    pub inner: &'a dyn Dynamics,
    /// The discount factor e^{−σ·dt} ≤ 1.
    pub factor: f64,
}

impl Dynamics for DiscountedStep<'_> {
    fn n(&self) -> usize {
        self.inner.n()
    }
    fn m(&self) -> usize {
        self.inner.m()
    }
    fn scratch_len(&self, batch: usize) -> usize {
        self.inner.scratch_len(batch)
    }
    fn forward(&self, x: DMatrixView<f64>, u: DMatrixView<f64>, mut y: DMatrixViewMut<f64>, scratch: &mut [f64]) {
        self.inner.forward(x, u, y.as_view_mut(), scratch);
        if self.factor != 1.0 {
            y *= self.factor;
        }
    }
    fn vjp(
        &self,
        x: DMatrixView<f64>,
        u: DMatrixView<f64>,
        y_bar: DMatrixView<f64>,
        mut x_bar: DMatrixViewMut<f64>,
        mut u_bar: DMatrixViewMut<f64>,
        scratch: &mut [f64],
    ) {
        if self.factor == 1.0 {
            return self.inner.vjp(x, u, y_bar, x_bar, u_bar, scratch);
        }
        // vjp accumulates and is linear in ȳ: scale what is there by 1/factor, add, scale back.
        x_bar /= self.factor;
        u_bar /= self.factor;
        self.inner.vjp(x, u, y_bar, x_bar.as_view_mut(), u_bar.as_view_mut(), scratch);
        x_bar *= self.factor;
        u_bar *= self.factor;
    }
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
    /// Whether any bias entry is nonzero: checked once here, not per right-hand side.
    biased: bool,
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
        let biased = bias.iter().any(|b| *b != 0.0);
        Self { wx, wu, bias, wx_t, wu_t, biased }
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

    fn linear_part(&self) -> Option<(&DMatrix<f64>, &DMatrix<f64>)> {
        Some((&self.wx, &self.wu))
    }

    fn as_affine_model(&self) -> Option<&AffineModel> {
        Some(self)
    }

    fn m(&self) -> usize {
        self.wu.ncols()
    }

    fn forward(&self, x: DMatrixView<f64>, u: DMatrixView<f64>, mut y: DMatrixViewMut<f64>, _scratch: &mut [f64]) {
        kernels::gemm(1.0, &self.wx, &x, 0.0, &mut y);
        kernels::gemm(1.0, &self.wu, &u, 1.0, &mut y);
        // A true model has no bias: a pass over Y for nothing (2 % of a (64, 8) gradient).
        if self.biased {
            for mut col in y.column_iter_mut() {
                col += &self.bias;
            }
        }
    }

    fn vjp(
        &self,
        _x: DMatrixView<f64>,
        _u: DMatrixView<f64>,
        y_bar: DMatrixView<f64>,
        mut x_bar: DMatrixViewMut<f64>,
        mut u_bar: DMatrixViewMut<f64>,
        _scratch: &mut [f64],
    ) {
        kernels::gemm(1.0, &self.wx_t, &y_bar, 1.0, &mut x_bar);
        kernels::gemm(1.0, &self.wu_t, &y_bar, 1.0, &mut u_bar);
    }
}
