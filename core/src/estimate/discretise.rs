//! A continuous-time linear(ised) system ẋ = Ax + w, E[wwᵀ] = Qc δ, over one interval Δ:
//! the transition Φ = e^{AΔ} and the process noise Qd = ∫₀^Δ e^{As} Qc e^{Aᵀs} ds, both from
//! one matrix exponential (Van Loan, 1978), exact for any A, so the filter's covariance does
//! not depend on how the interval is split.

use nalgebra::DMatrix;

/// (Φ, Qd) of (A, Qc) over `dt`.
pub fn van_loan(a: &DMatrix<f64>, qc: &DMatrix<f64>, dt: f64) -> (DMatrix<f64>, DMatrix<f64>) {
    let n = a.nrows();
    // M = [[−A, Qc], [0, Aᵀ]]·Δ; e^M = [[·, Φ⁻¹Qd], [0, Φᵀ]].
    let mut m = DMatrix::zeros(2 * n, 2 * n);
    m.view_mut((0, 0), (n, n)).copy_from(&(-a * dt));
    m.view_mut((0, n), (n, n)).copy_from(&(qc * dt));
    m.view_mut((n, n), (n, n)).copy_from(&(a.transpose() * dt));
    let e = m.exp();
    let phi = e.view((n, n), (n, n)).transpose();
    let mut qd = &phi * e.view((0, n), (n, n));
    // Symmetric in exact arithmetic; keep it so in floating point.
    qd = (&qd + qd.transpose()) * 0.5;
    (phi, qd)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_constant_velocity_model_has_its_closed_form() {
        let (q, dt) = (0.7, 0.013);
        let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, 0.0]);
        let qc = DMatrix::from_row_slice(2, 2, &[0.0, 0.0, 0.0, q]);
        let (phi, qd) = van_loan(&a, &qc, dt);
        let phi_exact = DMatrix::from_row_slice(2, 2, &[1.0, dt, 0.0, 1.0]);
        let qd_exact = DMatrix::from_row_slice(2, 2, &[dt.powi(3) / 3.0, dt.powi(2) / 2.0, dt.powi(2) / 2.0, dt]) * q;
        assert!((phi - phi_exact).amax() < 1e-14);
        assert!((qd - &qd_exact).amax() < 1e-12 * qd_exact.amax());
    }

    #[test]
    fn a_scalar_decay_has_its_closed_form() {
        // ẋ = −λx + w: Φ = e^{−λΔ}, Qd = q(1 − e^{−2λΔ})/(2λ).
        let (lambda, q, dt) = (3.0, 0.2, 0.4);
        let (phi, qd) = van_loan(&DMatrix::from_element(1, 1, -lambda), &DMatrix::from_element(1, 1, q), dt);
        assert!((phi[(0, 0)] - (-lambda * dt).exp()).abs() < 1e-14);
        let exact = q * (1.0 - (-2.0 * lambda * dt).exp()) / (2.0 * lambda);
        assert!((qd[(0, 0)] - exact).abs() < 1e-14);
    }
}
