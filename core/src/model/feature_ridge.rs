//! The affine part of a model on φ(x): ẋ ≈ Wx·φ(x) + Wu·u + w0 by ridge regression, each
//! feature's penalty relative to its own scale so no unit dominates.

use nalgebra::{DMatrix, DMatrixView, DVector};

use super::{AffineModel, Transition};
use crate::angles::AngleFeatures;
use crate::error::{CoreError, Result};

/// The penalty on each coefficient, relative to its feature's Σz² (a guard against collinear
/// features such as cos θ and the bias near one angle, not a prior).
pub const RELATIVE_RIDGE: f64 = 1e-6;

/// The ridge fit of ẋ on (φ(x), u, 1) over `items`.
pub fn ridge_on_features(items: &[Transition], features: &AngleFeatures, n: usize, m: usize) -> Result<AffineModel> {
    if items.is_empty() {
        return Err(CoreError::NotEnoughData { reason: "no transitions to fit the affine part on".into() });
    }
    let nf = features.dim(n);
    let p = nf + m + 1;
    let mut gram = DMatrix::<f64>::zeros(p, p);
    let mut cross = DMatrix::<f64>::zeros(p, n);
    let mut z = DMatrix::<f64>::zeros(p, 1);
    for tr in items {
        features.embed(&DMatrixView::from_slice(&tr.x, n, 1), &mut z.rows_mut(0, nf));
        z.rows_mut(nf, m).copy_from_slice(&tr.u);
        z[(p - 1, 0)] = 1.0;
        gram.ger(1.0, &z.column(0), &z.column(0), 1.0);
        cross.ger(1.0, &z.column(0), &DVector::from_column_slice(&tr.xdot), 1.0);
    }
    for i in 0..p {
        gram[(i, i)] += RELATIVE_RIDGE * gram[(i, i)] + 1e-12;
    }
    let w_t = gram
        .cholesky()
        .ok_or_else(|| CoreError::NotEnoughData {
            reason: "the features' Gram matrix is not positive definite".into(),
        })?
        .solve(&cross);
    let w = w_t.transpose();
    Ok(AffineModel::with_bias(
        w.columns(0, nf).into_owned(),
        w.columns(nf, m).into_owned(),
        w.column(p - 1).into_owned(),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Dynamics;

    #[test]
    fn a_pendulum_is_affine_in_sine_cosine_rate_and_torque() {
        // θ̈ = 14.7 sin θ − 0.03 θ̇ + 3u: exact in φ = (sin θ, cos θ, θ̇), whatever the angles.
        let f = |x: &[f64], u: f64| vec![x[1], 14.7 * x[0].sin() - 0.03 * x[1] + 3.0 * u];
        let items: Vec<Transition> = (0..40)
            .map(|k| {
                let x = vec![(k as f64 * 0.77).sin() * 6.0, (k as f64 * 1.3).cos() * 3.0];
                let u = (k as f64 * 0.41).sin();
                Transition { t: 0.0, h: 0.02, xdot: f(&x, u), x_next: x.clone(), x, u: vec![u] }
            })
            .collect();
        let features = AngleFeatures::new(&[true, false]);
        let model = ridge_on_features(&items, &features, 2, 1).unwrap();
        assert_eq!(model.wx().shape(), (2, 3));
        let x = DMatrix::from_column_slice(2, 1, &[2.0, -1.0]);
        let mut phi = DMatrix::zeros(3, 1);
        features.embed(&x.as_view(), &mut phi.as_view_mut());
        let mut y = DMatrix::zeros(2, 1);
        model.forward(phi.as_view(), DMatrix::from_element(1, 1, 0.5).as_view(), y.as_view_mut(), &mut []);
        let truth = f(&[2.0, -1.0], 0.5);
        assert!((y[(0, 0)] - truth[0]).abs() < 1e-5 && (y[(1, 0)] - truth[1]).abs() < 1e-4, "{y}");
    }
}
