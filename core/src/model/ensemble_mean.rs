//! The mean of several models as one: ẋ = (1/K) Σ f_k(x, u), what an estimator predicts with
//! when the learner's model is an ensemble.

use nalgebra::{DMatrixView, DMatrixViewMut};

use super::Dynamics;

/// The members' mean vector field, with the mean VJP.
#[derive(Debug)]
pub struct EnsembleMean<'a> {
    members: Vec<&'a dyn Dynamics>,
}

impl<'a> EnsembleMean<'a> {
    /// The mean of `members` (at least one, all of the same dimensions).
    pub fn new(members: Vec<&'a dyn Dynamics>) -> Self {
        Self { members }
    }
}

impl Dynamics for EnsembleMean<'_> {
    fn n(&self) -> usize {
        self.members[0].n()
    }
    fn m(&self) -> usize {
        self.members[0].m()
    }
    fn scratch_len(&self, batch: usize) -> usize {
        // One member's scratch and one output block, reused for every member.
        self.members.iter().map(|m| m.scratch_len(batch)).max().unwrap_or(0) + self.n() * batch
    }
    fn forward(&self, x: DMatrixView<f64>, u: DMatrixView<f64>, mut y: DMatrixViewMut<f64>, scratch: &mut [f64]) {
        let (n, batch) = (self.n(), x.ncols());
        let (out, rest) = scratch.split_at_mut(n * batch);
        y.fill(0.0);
        let k = self.members.len() as f64;
        for member in &self.members {
            member.forward(x, u, DMatrixViewMut::from_slice(out, n, batch), rest);
            y.iter_mut().zip(out.iter()).for_each(|(v, p)| *v += p / k);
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
        // The mean's VJP is the members' VJPs of Ȳ/K, summed (Ȳ/K in the output block).
        let (n, batch, k) = (self.n(), x.ncols(), self.members.len() as f64);
        let (out, rest) = scratch.split_at_mut(n * batch);
        out.iter_mut().zip(y_bar.iter()).for_each(|(o, v)| *o = v / k);
        let scaled = DMatrixView::from_slice(out, n, batch);
        for member in &self.members {
            member.vjp(x, u, scaled, x_bar.as_view_mut(), u_bar.as_view_mut(), rest);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{jacobians, AffineModel};
    use nalgebra::DMatrix;

    #[test]
    fn the_mean_of_two_affine_models_is_their_average_and_so_is_its_jacobian() {
        let a = AffineModel::new(DMatrix::from_row_slice(1, 1, &[2.0]), DMatrix::from_row_slice(1, 1, &[1.0]));
        let b = AffineModel::new(DMatrix::from_row_slice(1, 1, &[-4.0]), DMatrix::from_row_slice(1, 1, &[3.0]));
        let mean = EnsembleMean::new(vec![&a, &b]);
        let (x, u) = (DMatrix::from_element(1, 1, 1.5), DMatrix::from_element(1, 1, 2.0));
        let mut y = DMatrix::zeros(1, 1);
        let mut scratch = vec![0.0; mean.scratch_len(1)];
        mean.forward(x.as_view(), u.as_view(), y.as_view_mut(), &mut scratch);
        assert!((y[(0, 0)] - (-1.5 + 4.0)).abs() < 1e-15);
        let (ja, jb) = jacobians(&mean, &[1.5], &[2.0]);
        assert_eq!((ja[(0, 0)], jb[(0, 0)]), (-1.0, 2.0));
    }
}
