//! The linear (affine) policy u = Kx + k0.

use nalgebra::{DMatrix, DMatrixView, DMatrixViewMut, DVector};

use super::{add_row_sums, Policy};
use crate::error::{nonzero, Result};
use crate::kernels;

/// u = Kx (+ k0); parameters are K (column-major, m×n) followed by k0 when biased.
#[derive(Debug, Clone)]
pub struct LinearPolicy {
    n: usize,
    m: usize,
    bias: bool,
    params: Vec<f64>,
    /// Kᵀ, made by the first VJP after the parameters last changed: a solve's backward stages
    /// all read it, and transposing K at each one cost as much as the product.
    gain_t: std::sync::OnceLock<DMatrix<f64>>,
}

impl PartialEq for LinearPolicy {
    fn eq(&self, other: &Self) -> bool {
        (self.n, self.m, self.bias, &self.params) == (other.n, other.m, other.bias, &other.params)
    }
}

impl LinearPolicy {
    /// The zero policy (K = 0, k0 = 0).
    pub fn zeros(n: usize, m: usize, bias: bool) -> Result<Self> {
        nonzero("n", n)?;
        nonzero("m", m)?;
        let params = vec![0.0; m * n + if bias { m } else { 0 }];
        Ok(Self { n, m, bias, params, gain_t: std::sync::OnceLock::new() })
    }

    /// A policy with the given gain and no bias.
    pub fn from_gain(k: &DMatrix<f64>) -> Result<Self> {
        let mut p = Self::zeros(k.ncols(), k.nrows(), false)?;
        p.params.copy_from_slice(k.as_slice());
        Ok(p)
    }

    /// The gain K.
    pub fn gain(&self) -> DMatrixView<'_, f64> {
        DMatrixView::from_slice(&self.params[..self.m * self.n], self.m, self.n)
    }
}

impl Policy for LinearPolicy {
    fn n_inputs(&self) -> usize {
        self.n
    }

    fn n_outputs(&self) -> usize {
        self.m
    }

    fn params(&self) -> &[f64] {
        &self.params
    }

    fn params_mut(&mut self) -> &mut [f64] {
        self.gain_t = std::sync::OnceLock::new();
        &mut self.params
    }

    fn scratch_len(&self, _batch: usize) -> usize {
        0
    }

    fn forward(&self, _t: f64, x: DMatrixView<f64>, mut u: DMatrixViewMut<f64>, _scratch: &mut [f64]) {
        kernels::gemm(1.0, &self.gain(), &x, 0.0, &mut u);
        if self.bias {
            let k0 = &self.params[self.m * self.n..];
            for mut col in u.column_iter_mut() {
                for (c, b) in col.iter_mut().zip(k0) {
                    *c += b;
                }
            }
        }
    }

    fn vjp(
        &self,
        _t: f64,
        x: DMatrixView<f64>,
        u_bar: DMatrixView<f64>,
        mut x_bar: DMatrixViewMut<f64>,
        p_bar: &mut [f64],
        _scratch: &mut [f64],
    ) {
        let (m, n) = (self.m, self.n);
        let gain_t = self.gain_t.get_or_init(|| self.gain().transpose());
        kernels::gemm(1.0, gain_t, &u_bar, 1.0, &mut x_bar);
        let (k_bar, k0_bar) = p_bar.split_at_mut(m * n);
        let mut k_bar = DMatrixViewMut::from_slice(k_bar, m, n);
        kernels::gemm_nt(1.0, &u_bar, &x, 1.0, &mut k_bar);
        if self.bias {
            add_row_sums(&u_bar, k0_bar);
        }
    }

    fn clone_box(&self) -> Box<dyn Policy> {
        Box::new(self.clone())
    }

    fn as_affine(&self) -> Option<(DMatrix<f64>, DVector<f64>)> {
        let k0 = if self.bias {
            DVector::from_column_slice(&self.params[self.m * self.n..])
        } else {
            DVector::zeros(self.m)
        };
        Some((self.gain().into_owned(), k0))
    }
}
