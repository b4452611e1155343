//! The exact flow of an affine model ẋ = Ax + Bu + c over one interval with u held, and the
//! gradient of a squared endpoint error with respect to θ = [A | B | c], by the adjoint.
//!
//! The flow is a truncated Taylor series of the exponential, applied to vectors only
//! (x(s) = Σ sʲ/j! vⱼ with v₁ = θz, vⱼ₊₁ = A vⱼ), on substeps short enough (τ‖A‖₁ ≤ ½) that the
//! series reaches round-off: it is the ZOH step e^{Ah}x + ∫e^{As}ds (Bu + c) without forming a
//! matrix exponential. The adjoint λ(s) = e^{Aᵀ(h−s)} r is the same series run backwards, and
//! ∫₀ʰ λ(s) z(s)ᵀ ds is taken by 5-point Gauss–Legendre on each substep (exact to round-off for
//! these entire integrands at τ‖A‖ ≤ ½). Everything lives in reusable scratch: no allocation
//! per interval once the buffers have grown.

use nalgebra::{DMatrix, DVector};

/// The longest substep, as a multiple of 1/‖A‖₁.
const SUBSTEP_NORM: f64 = 0.5;
/// The most Taylor terms per substep (never reached at τ‖A‖₁ ≤ ½: about 20 suffice).
const MAX_TERMS: usize = 40;
/// Gauss–Legendre nodes on [0, 1] and their weights.
const GL_NODES: [f64; 5] =
    [0.046_910_077_030_668_0, 0.230_765_344_947_158_5, 0.5, 0.769_234_655_052_841_5, 0.953_089_922_969_332_0];
const GL_WEIGHTS: [f64; 5] = [
    0.118_463_442_528_094_5,
    0.239_314_335_249_683_2,
    0.284_444_444_444_444_4,
    0.239_314_335_249_683_2,
    0.118_463_442_528_094_5,
];

/// One interval's prediction and what the fit needs from it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeldFlowStats {
    /// ‖x_next − x(h)‖².
    pub squared_error: f64,
}

/// The flow of θ = [A | B | c] (n × (n + m + 1)) over held intervals, with reusable scratch.
#[derive(Debug, Clone)]
pub struct HeldFlow {
    n: usize,
    m: usize,
    a: DMatrix<f64>,
    a_t: DMatrix<f64>,
    forcing_b: DMatrix<f64>,
    norm: f64,
    powers: DMatrix<f64>,
    /// x at every quadrature node of every substep (n × 5S).
    nodes: DMatrix<f64>,
    forcing: DVector<f64>,
    state: DVector<f64>,
    next: DVector<f64>,
    lambda: DVector<f64>,
    lambda_sum: DVector<f64>,
    /// The prediction x(h) of the last [`HeldFlow::predict`].
    pub prediction: DVector<f64>,
    /// ∫₀ʰ z(s) ds with z = (x, u, 1) of the last call (the fit's linearised features).
    pub feature_integral: DVector<f64>,
}

impl HeldFlow {
    /// The flow of `theta` (n × (n + m + 1), columns [A | B | c]).
    pub fn new(theta: &DMatrix<f64>, m: usize) -> Self {
        let n = theta.nrows();
        let mut flow = Self {
            n,
            m,
            a: DMatrix::zeros(n, n),
            a_t: DMatrix::zeros(n, n),
            forcing_b: DMatrix::zeros(n, m + 1),
            norm: 0.0,
            powers: DMatrix::zeros(n, MAX_TERMS + 1),
            nodes: DMatrix::zeros(n, 5),
            forcing: DVector::zeros(n),
            state: DVector::zeros(n),
            next: DVector::zeros(n),
            lambda: DVector::zeros(n),
            lambda_sum: DVector::zeros(n),
            prediction: DVector::zeros(n),
            feature_integral: DVector::zeros(n + m + 1),
        };
        flow.set_theta(theta);
        flow
    }

    /// Replaces θ (same shape).
    pub fn set_theta(&mut self, theta: &DMatrix<f64>) {
        let (n, m) = (self.n, self.m);
        self.a.copy_from(&theta.columns(0, n));
        self.a_t = self.a.transpose();
        self.forcing_b.copy_from(&theta.columns(n, m + 1));
        self.norm = self.a.column_iter().map(|c| c.lp_norm(1)).fold(0.0, f64::max);
    }

    fn substeps(&self, h: f64) -> usize {
        ((h * self.norm / SUBSTEP_NORM).ceil() as usize).max(1)
    }

    /// Fills `powers` with v₀ = start, v₁ = A·start + forcing (if `forced`), vⱼ₊₁ = M vⱼ for
    /// M = A or Aᵀ; returns the number of terms used.
    fn taylor_powers(&mut self, transpose: bool, forced: bool, tau: f64) -> usize {
        let matrix = if transpose { &self.a_t } else { &self.a };
        self.powers.column_mut(0).copy_from(&self.state);
        let scale = self.state.norm() + tau * self.forcing.norm() + f64::MIN_POSITIVE;
        let mut coefficient = 1.0;
        for j in 0..MAX_TERMS {
            let (done, mut rest) = self.powers.columns_range_pair_mut(j, j + 1..);
            let mut out = rest.column_mut(0);
            out.gemv(1.0, matrix, &done.column(0), 0.0);
            if forced && j == 0 {
                out += &self.forcing;
            }
            coefficient *= tau / (j + 1) as f64;
            if coefficient * out.norm() <= 1e-17 * scale {
                return j + 2;
            }
        }
        MAX_TERMS + 1
    }

    /// Σⱼ (σʲ/j!) vⱼ over the first `terms` powers, written to `out`.
    fn series(powers: &DMatrix<f64>, terms: usize, sigma: f64, mut out: nalgebra::DVectorViewMut<f64>) {
        out.fill(0.0);
        let mut coefficient = 1.0;
        for j in 0..terms {
            out.axpy(coefficient, &powers.column(j), 1.0);
            coefficient *= sigma / (j + 1) as f64;
        }
    }

    /// x(h) from x(0) = `x` with `u` held (and the bias if `bias`), into [`HeldFlow::prediction`];
    /// also ∫₀ʰ z ds into [`HeldFlow::feature_integral`] and x at the quadrature nodes.
    pub fn predict(&mut self, x: &[f64], u: &[f64], bias: bool, h: f64) {
        let (n, m) = (self.n, self.m);
        let substeps = self.substeps(h);
        let tau = h / substeps as f64;
        self.forcing.fill(0.0);
        for (k, uk) in u.iter().enumerate() {
            self.forcing.axpy(*uk, &self.forcing_b.column(k), 1.0);
        }
        if bias {
            self.forcing += self.forcing_b.column(m);
        }
        if self.nodes.ncols() < 5 * substeps {
            self.nodes = DMatrix::zeros(n, 5 * substeps);
        }
        self.state.copy_from_slice(x);
        self.feature_integral.fill(0.0);
        for i in 0..substeps {
            let terms = self.taylor_powers(false, true, tau);
            for (q, node) in GL_NODES.iter().enumerate() {
                Self::series(&self.powers, terms, node * tau, self.nodes.column_mut(5 * i + q));
            }
            // ∫₀^τ x = Σ τʲ⁺¹/(j+1)! vⱼ
            let mut coefficient = tau;
            let mut integral = self.feature_integral.rows_mut(0, n);
            for j in 0..terms {
                integral.axpy(coefficient, &self.powers.column(j), 1.0);
                coefficient *= tau / (j + 2) as f64;
            }
            Self::series(&self.powers, terms, tau, self.next.rows_mut(0, n));
            std::mem::swap(&mut self.state, &mut self.next);
        }
        for (k, ui) in u.iter().enumerate() {
            self.feature_integral[n + k] = h * ui;
        }
        self.feature_integral[n + m] = if bias { h } else { 0.0 };
        self.prediction.copy_from(&self.state);
    }

    /// After [`HeldFlow::predict`]: with r = x_next − x(h), adds ∫₀ʰ λ(s) z(s)ᵀ ds to
    /// `integral` (n × (n + m + 1)), λ(s) = e^{Aᵀ(h−s)} r, so that ∂‖r‖²/∂θ = −2 × that
    /// integral. The bias column is left alone when `bias` is false.
    pub fn accumulate_gradient(
        &mut self,
        x_next: &[f64],
        u: &[f64],
        bias: bool,
        h: f64,
        integral: &mut DMatrix<f64>,
    ) -> HeldFlowStats {
        let n = self.n;
        let substeps = self.substeps(h);
        let tau = h / substeps as f64;
        for (s, (target, predicted)) in self.state.iter_mut().zip(x_next.iter().zip(self.prediction.iter())) {
            *s = target - predicted;
        }
        let squared_error = self.state.norm_squared();
        self.forcing.fill(0.0);
        self.lambda_sum.fill(0.0);
        for i in (0..substeps).rev() {
            // state holds λ at the substep's end; the series in (τ − σ) gives λ at each node.
            let terms = self.taylor_powers(true, false, tau);
            for (q, (node, weight)) in GL_NODES.iter().zip(GL_WEIGHTS).enumerate() {
                Self::series(&self.powers, terms, (1.0 - node) * tau, self.lambda.rows_mut(0, n));
                let w = weight * tau;
                integral.columns_mut(0, n).ger(w, &self.lambda, &self.nodes.column(5 * i + q), 1.0);
                self.lambda_sum.axpy(w, &self.lambda, 1.0);
            }
            Self::series(&self.powers, terms, tau, self.next.rows_mut(0, n));
            std::mem::swap(&mut self.state, &mut self.next);
        }
        let mut rest = integral.columns_mut(n, self.m + 1);
        for (k, ui) in u.iter().enumerate() {
            rest.column_mut(k).axpy(*ui, &self.lambda_sum, 1.0);
        }
        if bias {
            rest.column_mut(self.m).axpy(1.0, &self.lambda_sum, 1.0);
        }
        HeldFlowStats { squared_error }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lqr::{LqrTask, ZohStep};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random_theta(n: usize, m: usize, scale: f64, rng: &mut ChaCha8Rng) -> DMatrix<f64> {
        DMatrix::from_fn(n, n + m + 1, |_, _| scale * (rng.random::<f64>() - 0.5))
    }

    /// The flow equals the matrix-exponential ZOH step (nalgebra's Padé `exp`), also on long
    /// intervals that need several substeps.
    #[test]
    fn prediction_matches_the_matrix_exponential() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let (n, m) = (5, 2);
        for h in [0.003, 0.02, 0.4, 3.0] {
            let mut theta = random_theta(n, m, 4.0, &mut rng);
            theta.column_mut(n + m).fill(0.0);
            let task = LqrTask::new(
                theta.columns(0, n).into_owned(),
                theta.columns(n, m).into_owned(),
                DMatrix::identity(n, n),
                DMatrix::identity(m, m),
                1.0,
            )
            .unwrap();
            let zoh = ZohStep::new(&task, h).unwrap();
            let x: Vec<f64> = (0..n).map(|_| rng.random::<f64>() - 0.5).collect();
            let u: Vec<f64> = (0..m).map(|_| rng.random::<f64>() - 0.5).collect();
            let exact = zoh.apply(&DVector::from_column_slice(&x), &DVector::from_column_slice(&u));
            let mut flow = HeldFlow::new(&theta, m);
            flow.predict(&x, &u, false, h);
            let err = (&flow.prediction - &exact).norm() / exact.norm();
            assert!(err < 1e-12, "h = {h}: relative error {err:e}");
        }
    }

    /// ∂‖r‖²/∂θ from the adjoint equals central finite differences, bias included.
    #[test]
    fn gradient_matches_finite_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let (n, m) = (4, 2);
        let theta = random_theta(n, m, 3.0, &mut rng);
        let x: Vec<f64> = (0..n).map(|_| rng.random::<f64>() - 0.5).collect();
        let u: Vec<f64> = (0..m).map(|_| rng.random::<f64>() - 0.5).collect();
        let target: Vec<f64> = (0..n).map(|_| rng.random::<f64>() - 0.5).collect();
        let h = 0.7; // two substeps at this norm
        let loss = |theta: &DMatrix<f64>| {
            let mut flow = HeldFlow::new(theta, m);
            flow.predict(&x, &u, true, h);
            flow.prediction.iter().zip(&target).map(|(p, t)| (t - p).powi(2)).sum::<f64>()
        };
        let mut flow = HeldFlow::new(&theta, m);
        assert!(flow.substeps(h) >= 2);
        flow.predict(&x, &u, true, h);
        let mut integral = DMatrix::zeros(n, n + m + 1);
        flow.accumulate_gradient(&target, &u, true, h, &mut integral);
        let eps = 1e-6;
        for i in 0..n {
            for j in 0..n + m + 1 {
                let (mut plus, mut minus) = (theta.clone(), theta.clone());
                plus[(i, j)] += eps;
                minus[(i, j)] -= eps;
                let fd = (loss(&plus) - loss(&minus)) / (2.0 * eps);
                let adjoint = -2.0 * integral[(i, j)];
                assert!((fd - adjoint).abs() < 1e-7 * (1.0 + fd.abs()), "({i}, {j}): fd {fd}, adjoint {adjoint}");
            }
        }
    }

    /// ∫₀ʰ x(s) ds from the series equals the trapezoid rule on a fine grid of the exact flow.
    #[test]
    fn feature_integral_is_the_integral_of_the_flow() {
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let (n, m) = (3, 1);
        let theta = random_theta(n, m, 2.0, &mut rng);
        let (x, u, h) = (vec![0.3, -0.2, 0.5], vec![0.7], 0.9);
        let mut flow = HeldFlow::new(&theta, m);
        flow.predict(&x, &u, true, h);
        let integral = flow.feature_integral.clone();
        let steps = 4000;
        let mut trapezoid = DVector::zeros(n);
        let mut probe = HeldFlow::new(&theta, m);
        for k in 0..=steps {
            let s = h * k as f64 / steps as f64;
            let w = if k == 0 || k == steps { 0.5 } else { 1.0 } * h / steps as f64;
            if s == 0.0 {
                trapezoid += DVector::from_column_slice(&x) * w;
            } else {
                probe.predict(&x, &u, true, s);
                trapezoid += &probe.prediction * w;
            }
        }
        assert!((integral.rows(0, n) - &trapezoid).norm() < 1e-6 * trapezoid.norm());
        assert_eq!(integral[n], h * u[0]);
        assert_eq!(integral[n + m], h);
    }
}
