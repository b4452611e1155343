//! Angles as inputs: a network that reads θ directly sees θ and θ + 2π as different states and
//! must learn, from data that never wrap, that they are one. Feeding (sin θ, cos θ) instead
//! makes every function of the features periodic by construction.

use nalgebra::{DMatrixView, DMatrixViewMut};

/// x ↦ φ(x): each periodic coordinate θ replaced by (sin θ, cos θ), in place, the others kept.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct AngleFeatures {
    periodic: Vec<bool>,
}

impl AngleFeatures {
    /// The map for a state whose coordinates `periodic` marks (empty or all false: identity).
    pub fn new(periodic: &[bool]) -> Self {
        let periodic = if periodic.iter().any(|p| *p) { periodic.to_vec() } else { Vec::new() };
        Self { periodic }
    }

    /// Whether φ(x) = x.
    pub fn is_identity(&self) -> bool {
        self.periodic.is_empty()
    }

    /// Which coordinates are angles (empty for the identity).
    pub fn periodic(&self) -> &[bool] {
        &self.periodic
    }

    /// dim φ(x) for a state of dimension `n`.
    pub fn dim(&self, n: usize) -> usize {
        n + self.periodic.iter().filter(|p| **p).count()
    }

    /// Writes φ(X) into `out` (dim×B).
    pub fn embed(&self, x: &DMatrixView<f64>, out: &mut DMatrixViewMut<f64>) {
        for b in 0..x.ncols() {
            let mut row = 0;
            for i in 0..x.nrows() {
                if self.periodic.get(i).copied().unwrap_or(false) {
                    let (s, c) = x[(i, b)].sin_cos();
                    out[(row, b)] = s;
                    out[(row + 1, b)] = c;
                    row += 2;
                } else {
                    out[(row, b)] = x[(i, b)];
                    row += 1;
                }
            }
        }
    }

    /// Adds (∂φ/∂X)ᵀΦ̄ to `x_bar`: d(sin θ) = cos θ dθ, d(cos θ) = −sin θ dθ.
    pub fn pullback(&self, x: &DMatrixView<f64>, phi_bar: &DMatrixView<f64>, x_bar: &mut DMatrixViewMut<f64>) {
        for b in 0..x.ncols() {
            let mut row = 0;
            for i in 0..x.nrows() {
                if self.periodic.get(i).copied().unwrap_or(false) {
                    let (s, c) = x[(i, b)].sin_cos();
                    x_bar[(i, b)] += c * phi_bar[(row, b)] - s * phi_bar[(row + 1, b)];
                    row += 2;
                } else {
                    x_bar[(i, b)] += phi_bar[(row, b)];
                    row += 1;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DMatrix;

    #[test]
    fn angles_become_sine_and_cosine_and_the_pullback_matches_finite_differences() {
        let features = AngleFeatures::new(&[false, true, false]);
        assert_eq!(features.dim(3), 4);
        let x = DMatrix::from_column_slice(3, 2, &[0.5, 1.2, -2.0, 0.1, -3.0, 4.0]);
        let mut phi = DMatrix::zeros(4, 2);
        features.embed(&x.as_view(), &mut phi.as_view_mut());
        assert_eq!(phi.column(0).as_slice(), &[0.5, 1.2f64.sin(), 1.2f64.cos(), -2.0]);
        let phi_bar = DMatrix::from_column_slice(4, 2, &[1.0, -0.3, 0.7, 2.0, 0.2, 0.4, -1.1, 0.5]);
        let mut x_bar = DMatrix::zeros(3, 2);
        features.pullback(&x.as_view(), &phi_bar.as_view(), &mut x_bar.as_view_mut());
        let eps = 1e-6;
        for b in 0..2 {
            for i in 0..3 {
                let (mut xp, mut xm) = (x.clone(), x.clone());
                xp[(i, b)] += eps;
                xm[(i, b)] -= eps;
                let (mut pp, mut pm) = (DMatrix::zeros(4, 2), DMatrix::zeros(4, 2));
                features.embed(&xp.as_view(), &mut pp.as_view_mut());
                features.embed(&xm.as_view(), &mut pm.as_view_mut());
                let fd = (pp - pm).component_mul(&phi_bar).sum() / (2.0 * eps);
                assert!((fd - x_bar[(i, b)]).abs() < 1e-8, "{fd} vs {}", x_bar[(i, b)]);
            }
        }
        assert!(AngleFeatures::new(&[false, false]).is_identity());
    }
}
