//! Fitting ẋ = Ax + Bu + c from timestamped states alone: the model's exact flow over each
//! observed interval (u held, the true h from the timestamps) is matched to the next observed
//! state, min Σₖ ‖x_{k+1} − Φ(hₖ)xₖ − Γ(hₖ)uₖ‖² + μ‖θ‖².
//!
//! The minimiser is found by Levenberg–Marquardt with the Jacobian's leading term: the residual
//! moves by −δθ·wₖ to first order in h‖A‖, with wₖ = ∫ z ds the integrated features, so each
//! step solves a damped ridge system in Σ wₖwₖᵀ against the *exact* gradient from
//! [`HeldFlow`]'s adjoint, and is kept only if the exact objective falls. A fixed point is
//! therefore a true stationary point; the approximation sets only the rate. The damping matters
//! on poorly excited data (one short trajectory), where undamped steps run off along directions
//! the data hardly see and the first-order Jacobian stops describing them.

use nalgebra::DMatrix;

use super::{HeldFlow, Transition};
use crate::error::{CoreError, Result};

/// A start whose ‖Â‖₁ exceeds the other start's by more than this factor is not taken.
pub const NORM_RATIO: f64 = 8.0;

/// The Levenberg–Marquardt iteration's budget.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FlowFit {
    /// At most this many trial steps (accepted or not).
    pub max_iterations: usize,
    /// Stop when an accepted step lowers the objective by less than this fraction.
    pub tolerance: f64,
}

impl Default for FlowFit {
    fn default() -> Self {
        Self { max_iterations: 40, tolerance: 1e-8 }
    }
}

pub use timeless_record::FlowFitReport;

/// The objective's pieces at one θ: Σ‖r‖², G = ∫λzᵀ summed (= −½∂rss/∂θ), N = Σ wwᵀ.
struct Linearisation {
    rss: f64,
    gradient: DMatrix<f64>,
    normal: DMatrix<f64>,
}

fn linearise(flow: &mut HeldFlow, theta: &DMatrix<f64>, intervals: &[&Transition], bias: bool) -> Linearisation {
    let (n, p) = (theta.nrows(), theta.ncols());
    flow.set_theta(theta);
    let mut normal = DMatrix::zeros(p, p);
    let mut gradient = DMatrix::zeros(n, p);
    let mut rss = 0.0;
    for tr in intervals {
        flow.predict(&tr.x, &tr.u, bias, tr.h);
        normal.ger(1.0, &flow.feature_integral, &flow.feature_integral, 1.0);
        rss += flow.accumulate_gradient(&tr.x_next, &tr.u, bias, tr.h, &mut gradient).squared_error;
    }
    Linearisation { rss, gradient, normal }
}

impl FlowFit {
    /// Picks the start of the fit: of `theta` (the finite-difference fit) and `warm` (the
    /// previous fit; all zeros before the first), the one whose flow matches the states of
    /// `items` better (Σ‖r‖², unpenalised), unless its ‖Â‖₁ is more than [`NORM_RATIO`] times
    /// the other's.
    ///
    /// Both rules alone fail on some seed (measured, (64, 8), e = 2). Continuation alone (always
    /// `warm`): on task seed 0 at episode 1 the previous model, fitted on one trajectory, is far
    /// off (Σ‖r‖² 58 against 0.04) and the fit from it never converges; the run ended at 3.3·J*.
    /// The better match alone: on task seed 2 at episode 4 the finite-difference fit matches
    /// better (0.12 against 0.86) with ‖Â‖₁ = 24,792 (the true 23.3: huge entries along
    /// directions the poorly excited states hardly visit), the fit from it never converges,
    /// and the run ended at 1.71·J*.
    pub fn choose_start(&self, theta: &mut DMatrix<f64>, warm: &DMatrix<f64>, items: &[Transition], bias: bool) {
        if warm.shape() != theta.shape() || warm.iter().all(|v| *v == 0.0) {
            return;
        }
        let intervals: Vec<&Transition> = items.iter().filter(|tr| tr.h > 0.0).collect();
        let n = theta.nrows();
        let m = theta.ncols() - n - 1;
        let mut flow = HeldFlow::new(theta, m);
        let mut rss = |theta: &DMatrix<f64>| {
            flow.set_theta(theta);
            intervals
                .iter()
                .map(|tr| {
                    flow.predict(&tr.x, &tr.u, bias, tr.h);
                    flow.prediction.iter().zip(&tr.x_next).map(|(a, b)| (a - b).powi(2)).sum::<f64>()
                })
                .sum::<f64>()
        };
        let (here, there) = (rss(theta), rss(warm));
        let norm = |t: &DMatrix<f64>| t.columns(0, n).column_iter().map(|c| c.lp_norm(1)).fold(0.0, f64::max);
        let (norm_here, norm_there) = (norm(theta), norm(warm));
        let warm_wins = match (here.is_finite(), there.is_finite()) {
            (_, false) => false,
            (false, true) => true,
            (true, true) if norm_here > NORM_RATIO * norm_there => true,
            (true, true) if norm_there > NORM_RATIO * norm_here => false,
            (true, true) => there < here,
        };
        if warm_wins {
            theta.copy_from(warm);
        }
    }

    /// The fit's linearisation at θ as a regression: features wₖ = ∫z ds (columns) and
    /// pseudo-targets rₖ + θwₖ, whose least-squares fit is the Gauss–Newton step's. A penalty
    /// can be chosen on them exactly as for a ridge regression on ẋ labels.
    pub fn linearised_regression(
        &self,
        theta: &DMatrix<f64>,
        items: &[Transition],
        bias: bool,
    ) -> (DMatrix<f64>, DMatrix<f64>) {
        let (n, p) = (theta.nrows(), theta.ncols());
        let intervals: Vec<&Transition> = items.iter().filter(|tr| tr.h > 0.0).collect();
        let mut flow = HeldFlow::new(theta, p - n - 1);
        let mut features = DMatrix::zeros(p, intervals.len());
        let mut targets = DMatrix::zeros(n, intervals.len());
        for (j, tr) in intervals.iter().enumerate() {
            flow.predict(&tr.x, &tr.u, bias, tr.h);
            features.column_mut(j).copy_from(&flow.feature_integral);
            let mut y = targets.column_mut(j);
            y.copy_from_slice(&tr.x_next);
            y -= &flow.prediction;
            y.gemv(1.0, theta, &flow.feature_integral, 1.0);
        }
        (features, targets)
    }

    /// Refines θ = [A | B | c] (n × (n + m + 1)) in place on the intervals of `items` with
    /// h > 0 from its current value ([`FlowFit::choose_start`] picks it). `relative_penalty` is
    /// the ridge penalty relative to the integrated features' scale (as the ridge regression's
    /// is to its features'), pulling θ to zero; without a `bias` the last column stays zero.
    pub fn refine(
        &self,
        theta: &mut DMatrix<f64>,
        items: &[Transition],
        bias: bool,
        relative_penalty: f64,
    ) -> Result<FlowFitReport> {
        let (n, p) = (theta.nrows(), theta.ncols());
        let m = p - n - 1;
        let intervals: Vec<&Transition> = items.iter().filter(|tr| tr.h > 0.0).collect();
        if intervals.is_empty() {
            return Err(CoreError::NotEnoughData { reason: "no observed intervals to match".into() });
        }
        let parametric = if bias { p } else { p - 1 };
        let mut flow = HeldFlow::new(theta, m);
        let mut here = linearise(&mut flow, theta, &intervals, bias);
        if !here.rss.is_finite() {
            return Err(CoreError::NonFinite { field: "trajectory-matching fit (the start's flow diverged)" });
        }
        // The penalty is fixed from the first linearisation, so the objective does not move.
        let scale = (0..n + m).map(|i| here.normal[(i, i)]).sum::<f64>() / (n + m) as f64;
        let scale = scale.max(f64::MIN_POSITIVE);
        let mu = relative_penalty.max(1e-12) * scale;
        let objective = |theta: &DMatrix<f64>, rss: f64| rss + mu * theta.columns(0, parametric).norm_squared();
        let mut loss = objective(theta, here.rss);
        let mut report =
            FlowFitReport { iterations: 0, rejected: 0, initial_rss: here.rss, final_rss: here.rss, converged: false };
        // Levenberg–Marquardt damping ν on top of the ridge μ, relative to the same scale.
        let mut nu = 1e-6 * scale;
        while report.iterations < self.max_iterations {
            report.iterations += 1;
            // δθ = (G − μθ)(N + (μ + ν)I)⁻¹
            let mut system = here.normal.clone();
            let mut rhs = &here.gradient - &*theta * mu;
            for i in 0..parametric {
                system[(i, i)] += mu + nu;
            }
            if !bias {
                system.row_mut(p - 1).fill(0.0);
                system.column_mut(p - 1).fill(0.0);
                system[(p - 1, p - 1)] = 1.0;
                rhs.column_mut(p - 1).fill(0.0);
            }
            let chol = system.cholesky().ok_or(CoreError::Singular { what: "trajectory-matching normal matrix" })?;
            let step = chol.solve(&rhs.transpose()).transpose();
            // The linearised model's decrease, ⟨rhs, δ⟩ + ν‖δ‖²: once it is below the tolerance
            // no step can do better, and trying would only trade round-off for rejections.
            let predicted = rhs.dot(&step) + nu * step.norm_squared();
            if predicted < self.tolerance * loss {
                report.converged = true;
                break;
            }
            let candidate = &*theta + step;
            let there = linearise(&mut flow, &candidate, &intervals, bias);
            let candidate_loss = objective(&candidate, there.rss);
            if !(candidate_loss.is_finite() && candidate_loss <= loss) {
                report.rejected += 1;
                nu *= 4.0;
                if nu > 1e12 * scale {
                    break;
                }
                continue;
            }
            let decrease = (loss - candidate_loss) / loss.max(f64::MIN_POSITIVE);
            *theta = candidate;
            loss = candidate_loss;
            here = there;
            report.final_rss = here.rss;
            nu = (nu / 3.0).max(1e-12 * scale);
            if decrease < self.tolerance {
                report.converged = true;
                break;
            }
        }
        Ok(report)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lqr::{LqrTask, ZohStep};
    use nalgebra::DVector;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Noise-free data at intervals U[dt/2, 2dt]: the trajectory-matching fit recovers A and B
    /// to round-off from the finite-difference start, which is off by O(h‖A‖).
    #[test]
    fn recovers_the_true_model_from_states_alone() {
        let (n, m) = (6, 2);
        let task = LqrTask::random(n, m, 11).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let dt = 0.05;
        let mut items = Vec::new();
        for _ in 0..400 {
            let x: Vec<f64> = (0..n).map(|_| rng.random::<f64>() - 0.5).collect();
            let u: Vec<f64> = (0..m).map(|_| rng.random::<f64>() - 0.5).collect();
            let h = dt * (0.5 + 1.5 * rng.random::<f64>());
            let next =
                ZohStep::new(&task, h).unwrap().apply(&DVector::from_column_slice(&x), &DVector::from_column_slice(&u));
            let xdot = next.iter().zip(&x).map(|(b, a)| (b - a) / h).collect();
            items.push(Transition { t: 0.0, h, x, u, xdot, x_next: next.as_slice().to_vec() });
        }
        // The finite-difference fit, by least squares on (x, u, 1).
        let p = n + m + 1;
        let mut z = DMatrix::zeros(p, items.len());
        let mut y = DMatrix::zeros(n, items.len());
        for (j, tr) in items.iter().enumerate() {
            z.view_mut((0, j), (n, 1)).copy_from_slice(&tr.x);
            z.view_mut((n, j), (m, 1)).copy_from_slice(&tr.u);
            z[(n + m, j)] = 1.0;
            y.column_mut(j).copy_from_slice(&tr.xdot);
        }
        let gram = &z * z.transpose();
        let mut theta = gram.cholesky().unwrap().solve(&(&z * y.transpose())).transpose();
        let truth = |theta: &DMatrix<f64>| {
            (theta.columns(0, n) - &task.a).norm() / task.a.norm()
                + (theta.columns(n, m) - &task.b).norm() / task.b.norm()
        };
        let before = truth(&theta);
        let report = FlowFit::default().refine(&mut theta, &items, true, 1e-12).unwrap();
        let after = truth(&theta);
        assert!(before > 1e-3, "the finite-difference start is biased ({before:e})");
        assert!(after < 1e-7, "recovered to {after:e} (from {before:e}), {report:?}");
        assert!(report.converged && report.final_rss < 1e-18 * report.initial_rss.max(1.0), "{report:?}");
        assert!(theta.column(n + m).norm() < 1e-8);
    }

    /// With noisy targets the fit still ends at a stationary point of the penalised objective:
    /// the exact gradient vanishes there.
    #[test]
    fn ends_at_a_stationary_point() {
        let (n, m) = (3, 1);
        let task = LqrTask::random(n, m, 4).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let mut items = Vec::new();
        for _ in 0..200 {
            let x: Vec<f64> = (0..n).map(|_| rng.random::<f64>() - 0.5).collect();
            let u = vec![rng.random::<f64>() - 0.5];
            let h = 0.02 + 0.08 * rng.random::<f64>();
            let mut next =
                ZohStep::new(&task, h).unwrap().apply(&DVector::from_column_slice(&x), &DVector::from_vec(u.clone()));
            next.iter_mut().for_each(|v| *v += 0.01 * (rng.random::<f64>() - 0.5));
            items.push(Transition { t: 0.0, h, x, u, xdot: vec![0.0; n], x_next: next.as_slice().to_vec() });
        }
        let mut theta = DMatrix::zeros(n, n + m + 1);
        let tight = FlowFit { max_iterations: 200, tolerance: 1e-15 };
        let report = tight.refine(&mut theta, &items, false, 1e-6).unwrap();
        assert!(report.converged, "{report:?}");
        assert_eq!(theta.column(n + m).norm(), 0.0);
        // Gradient of rss + μ‖θ‖² at the end, with μ from the same first linearisation.
        let mut flow = HeldFlow::new(&theta, m);
        let mut integral = DMatrix::zeros(n, n + m + 1);
        let mut normal_trace = 0.0;
        for tr in &items {
            flow.predict(&tr.x, &tr.u, false, tr.h);
            flow.accumulate_gradient(&tr.x_next, &tr.u, false, tr.h, &mut integral);
        }
        let mut flow0 = HeldFlow::new(&DMatrix::zeros(n, n + m + 1), m);
        for tr in &items {
            flow0.predict(&tr.x, &tr.u, false, tr.h);
            normal_trace += flow0.feature_integral.rows(0, n + m).norm_squared();
        }
        let mu = 1e-6 * normal_trace / (n + m) as f64;
        let gradient = (-2.0 * integral + 2.0 * mu * &theta).columns(0, n + m).norm();
        let scale = 2.0 * mu * theta.norm() + 1e-3;
        assert!(gradient < 1e-8 * scale.max(1.0), "gradient {gradient:e}");
    }

    /// The start that matches the states better wins, unless its ‖Â‖₁ is far above the
    /// other's; an unfitted (zero) or diverging previous fit never starts.
    #[test]
    fn the_better_matching_start_wins_unless_its_norm_is_far_off() {
        let (n, m) = (2, 1);
        let items = vec![Transition {
            t: 0.0,
            h: 0.1,
            x: vec![1.0, 0.0],
            u: vec![0.0],
            xdot: vec![0.0; n],
            x_next: vec![1.0, 0.0],
        }];
        let fit = FlowFit::default();
        let model = |a00: f64, a11: f64| {
            let mut t = DMatrix::zeros(n, n + m + 1);
            t[(0, 0)] = a00;
            t[(1, 1)] = a11;
            t
        };
        let chosen = |fd: &DMatrix<f64>, warm: &DMatrix<f64>| {
            let mut theta = fd.clone();
            fit.choose_start(&mut theta, warm, &items, false);
            theta
        };
        // x is a fixed point of the zero model: the closer to zero, the better the match.
        let (close, far) = (model(-0.1, 0.0), model(-1.0, 0.0));
        assert_eq!(chosen(&far, &close), close, "the previous fit matches better");
        assert_eq!(chosen(&close, &far), close, "the finite-difference fit matches better");
        // A better match with a huge norm where the states never go (x₂ = 0) is not taken.
        let wild = model(-0.01, -100.0);
        assert_eq!(chosen(&wild, &close), close, "a start with 100× the norm is refused");
        assert_eq!(chosen(&close, &DMatrix::zeros(n, n + m + 1)), close, "an unfitted previous model never starts");
        let mut nan = close.clone();
        nan[(0, 0)] = f64::NAN;
        assert_eq!(chosen(&far, &nan), far, "a previous model whose flow diverges never starts");
    }
}
