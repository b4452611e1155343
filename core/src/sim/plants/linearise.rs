//! The linearisation of a plant at its set point and the LQR gain of it: the reference a
//! learned policy on a nonlinear plant is compared with.

use nalgebra::DMatrix;

use super::VectorField;
use crate::cost::QuadraticCost;
use crate::error::Result;
use crate::lqr::{LqrTask, RiccatiOptimum};

/// (A, B) = (∂f/∂x, ∂f/∂u) at (x*, u*) by central differences (step 1e-6 relative).
pub fn linearise(field: &dyn VectorField, x_star: &[f64], u_star: &[f64]) -> (DMatrix<f64>, DMatrix<f64>) {
    let (n, m) = (field.n(), field.m());
    let mut plus = vec![0.0; n];
    let mut minus = vec![0.0; n];
    let mut column = |z: &[f64], which: usize, eps: f64, out: &mut DMatrix<f64>, col: usize| {
        let (mut zp, mut zm) = (z.to_vec(), z.to_vec());
        zp[which] += eps;
        zm[which] -= eps;
        let (xp, up, xm, um) =
            if z.len() == n { (&zp[..], u_star, &zm[..], u_star) } else { (x_star, &zp[..], x_star, &zm[..]) };
        field.f(xp, up, &mut plus);
        field.f(xm, um, &mut minus);
        for i in 0..n {
            out[(i, col)] = (plus[i] - minus[i]) / (2.0 * eps);
        }
    };
    let mut a = DMatrix::zeros(n, n);
    let mut b = DMatrix::zeros(n, m);
    for j in 0..n {
        column(x_star, j, 1e-6 * x_star[j].abs().max(1.0), &mut a, j);
    }
    for j in 0..m {
        column(u_star, j, 1e-6 * u_star[j].abs().max(1.0), &mut b, j);
    }
    (a, b)
}

/// The infinite-horizon LQR gain K (u − u* = K(x − x*)) of (A, B) for the cost's Q and R: the
/// Riccati equation integrated backwards over `settle` seconds, long enough for P to converge.
pub fn infinite_horizon_gain(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    cost: &QuadraticCost,
    settle: f64,
) -> Result<DMatrix<f64>> {
    let task = LqrTask::new(a.clone(), b.clone(), cost.q.clone(), cost.r.clone(), settle)?;
    Ok(RiccatiOptimum::solve(&task)?.gain(0.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug)]
    struct Linear(DMatrix<f64>, DMatrix<f64>);
    impl VectorField for Linear {
        fn n(&self) -> usize {
            self.0.nrows()
        }
        fn m(&self) -> usize {
            self.1.ncols()
        }
        fn f(&self, x: &[f64], u: &[f64], xdot: &mut [f64]) {
            let y =
                &self.0 * nalgebra::DVector::from_column_slice(x) + &self.1 * nalgebra::DVector::from_column_slice(u);
            xdot.copy_from_slice(y.as_slice());
        }
    }

    #[test]
    fn a_linear_field_linearises_to_itself_and_its_gain_solves_the_care() {
        let task = LqrTask::random(3, 2, 4).unwrap();
        let field = Linear(task.a.clone(), task.b.clone());
        let (a, b) = linearise(&field, &[0.3, -0.2, 0.1], &[0.5, 1.0]);
        assert!((&a - &task.a).abs().max() < 1e-8 && (&b - &task.b).abs().max() < 1e-8);
        let cost = QuadraticCost::at_origin(task.q.clone(), task.r.clone());
        let k = infinite_horizon_gain(&a, &b, &cost, 10.0).unwrap();
        // The stationary P satisfies the CARE AᵀP + PA − PBR⁻¹BᵀP + Q = 0, and K = −R⁻¹BᵀP.
        let lqr = LqrTask::new(a.clone(), b.clone(), task.q.clone(), task.r.clone(), 10.0).unwrap();
        let p = RiccatiOptimum::solve(&lqr).unwrap().p0;
        let r_inv = task.r.clone().try_inverse().unwrap();
        let residual = a.transpose() * &p + &p * &a - &p * &b * &r_inv * b.transpose() * &p + &task.q;
        assert!(residual.abs().max() < 1e-6 * p.abs().max(), "{residual}");
        assert!((k + &r_inv * b.transpose() * &p).abs().max() < 1e-9);
    }
}
