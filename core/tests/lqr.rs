//! LQR references against closed forms and sampling.

use nalgebra::{DMatrix, DVector};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use timeless_core::eval::expected::monte_carlo_cost;
use timeless_core::gradient::ClosedLoopCost;
use timeless_core::lqr::{
    affine_policy_cost, linear_policy_cost, CertaintyEquivalentGain, LqrTask, RiccatiOptimum, StaticOptimum, ZohStep,
};
use timeless_core::model::AffineModel;
use timeless_core::ode::{integrate, NoObserver, SolveOptions};
use timeless_core::policy::LinearPolicy;

/// Σ of all entries of A, B, Q, R of `LqrTask::random(2, 1, 0)`.
const FINGERPRINT: f64 = 8.158515531771828;

#[test]
fn same_seed_same_task_and_different_seed_different_task() {
    assert_eq!(LqrTask::random(5, 3, 11).unwrap(), LqrTask::random(5, 3, 11).unwrap());
    assert_ne!(LqrTask::random(5, 3, 11).unwrap(), LqrTask::random(5, 3, 12).unwrap());
    // Pinned: the task distribution must not drift between machines or releases silently.
    let t = LqrTask::random(2, 1, 0).unwrap();
    let fingerprint: f64 = t.a.sum() + t.b.sum() + t.q.sum() + t.r.sum();
    println!("fingerprint {fingerprint:.15}");
    assert!((fingerprint - FINGERPRINT).abs() < 1e-12, "{fingerprint:.15}");
    assert!(t.q.clone().cholesky().is_some() && t.r.clone().cholesky().is_some());
}

#[test]
fn zoh_step_matches_an_ode_solve_for_any_interval() {
    let task = LqrTask::random(4, 2, 3).unwrap();
    let x = DVector::from_vec(vec![1.0, -0.5, 0.3, 2.0]);
    let u = DVector::from_vec(vec![0.7, -1.1]);
    for &h in &[1e-4, 0.013, 0.37, 1.9] {
        let step = ZohStep::new(&task, h).unwrap();
        // The ODE ẋ = Ax + Bu with u held: integrate a linear policy-free closed loop by hand.
        struct Held<'a>(&'a LqrTask, DVector<f64>);
        impl timeless_core::ode::OdeSystem for Held<'_> {
            fn dim(&self) -> usize {
                self.0.n()
            }
            fn rhs(&mut self, _t: f64, y: &[f64], d: &mut [f64]) {
                d.copy_from_slice(&self.0.derivative(y, self.1.as_slice()));
            }
        }
        let mut y = x.as_slice().to_vec();
        integrate(&mut Held(&task, u.clone()), &SolveOptions::dopri5(1e-12, 1e-14), 0.0, h, &mut y, &mut NoObserver)
            .unwrap();
        let exact = step.apply(&x, &u);
        let err = (DVector::from_vec(y) - &exact).amax();
        assert!(err < 1e-9 * exact.amax().max(1.0), "h = {h}: {err}");
    }
    assert!(ZohStep::new(&task, 0.0).is_err());
    assert!(ZohStep::new(&task, -0.1).is_err());
}

#[test]
fn closed_form_cost_equals_monte_carlo_within_its_standard_error() {
    let task = LqrTask::random(4, 2, 5).unwrap();
    let riccati = RiccatiOptimum::solve(&task).unwrap();
    let k = riccati.gain(0.5) * 0.7;
    let exact = linear_policy_cost(&task, &k);
    let policy = LinearPolicy::from_gain(&k).unwrap();
    let estimate = monte_carlo_cost(&task, &policy, 4000, 9).unwrap();
    let z = (estimate.mean - exact) / estimate.std_error;
    assert!(z.abs() < 4.0, "exact {exact}, MC {} ± {} (z = {z})", estimate.mean, estimate.std_error);
    assert!(estimate.std_error < 0.05 * exact);
}

#[test]
fn closed_form_cost_equals_the_exact_expectation_by_ode() {
    // E[x0ᵀPx0] = Σ_i e_iᵀPe_i: one closed-loop solve from X0 = I gives the exact expectation.
    let task = LqrTask::random(6, 2, 6).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let k = DMatrix::from_fn(2, 6, |_, _| {
        let z: f64 = StandardNormal.sample(&mut rng);
        0.5 * z
    });
    let k0 = DVector::from_vec(vec![0.3, -0.2]);
    let mut policy = LinearPolicy::zeros(6, 2, true).unwrap();
    timeless_core::policy::Policy::params_mut(&mut policy)[..12].copy_from_slice(k.as_slice());
    timeless_core::policy::Policy::params_mut(&mut policy)[12..].copy_from_slice(k0.as_slice());
    let model = AffineModel::new(task.a.clone(), task.b.clone());
    // Column 7 is x0 = 0: the bias-only cost; the expectation adds it once.
    let mut x0 = DMatrix::zeros(6, 7);
    x0.view_mut((0, 0), (6, 6)).copy_from(&DMatrix::identity(6, 6));
    let mut closed = ClosedLoopCost::new(&model, &policy, &task.q, &task.r, 7, 1.0);
    let mut y = closed.initial_state(&x0);
    integrate(&mut closed, &SolveOptions::dopri5(1e-11, 1e-13), 0.0, 1.0, &mut y, &mut NoObserver).unwrap();
    let costs = closed.column_costs(&y);
    // With a bias J(x0) = x0ᵀPx0 + 2pᵀx0 + c, so for x0 ~ N(0, I): E[J] = tr P + c, and
    // Σ_i (J(e_i) + J(−e_i))/2 = tr P + n·c, with c = J(0) (column 7).
    let mut neg = DMatrix::zeros(6, 7);
    neg.view_mut((0, 0), (6, 6)).copy_from(&(-DMatrix::<f64>::identity(6, 6)));
    let mut closed_neg = ClosedLoopCost::new(&model, &policy, &task.q, &task.r, 7, 1.0);
    let mut y_neg = closed_neg.initial_state(&neg);
    integrate(&mut closed_neg, &SolveOptions::dopri5(1e-11, 1e-13), 0.0, 1.0, &mut y_neg, &mut NoObserver).unwrap();
    let costs_neg = closed_neg.column_costs(&y_neg);
    let c = costs[6];
    let expected: f64 = (0..6).map(|i| 0.5 * (costs[i] + costs_neg[i])).sum::<f64>() - 5.0 * c;
    let closed_form = affine_policy_cost(&task, &k, &k0);
    assert!((expected - closed_form).abs() < 1e-8 * closed_form, "{expected} vs {closed_form}");
}

#[test]
fn closed_form_cost_stays_accurate_for_stiff_closed_loops() {
    // A large gain makes ‖A + BK‖T ≫ 1, where a single Van Loan exponential cancels badly.
    let task = LqrTask::random(3, 3, 2).unwrap();
    let k = -DMatrix::identity(3, 3) * 400.0 * task.b.clone().try_inverse().unwrap();
    let exact = linear_policy_cost(&task, &k);
    let mc = monte_carlo_cost(&task, &LinearPolicy::from_gain(&k).unwrap(), 2000, 4).unwrap();
    assert!(exact > 0.0 && exact.is_finite());
    assert!(((mc.mean - exact) / mc.std_error).abs() < 4.0, "{exact} vs {mc:?}");
}

#[test]
fn scalar_riccati_matches_its_closed_form() {
    let (a, b, q, r) = (0.8, 1.3, 2.0, 0.5);
    let task = LqrTask::new(
        DMatrix::from_element(1, 1, a),
        DMatrix::from_element(1, 1, b),
        DMatrix::from_element(1, 1, q),
        DMatrix::from_element(1, 1, r),
        1.5,
    )
    .unwrap();
    let riccati = RiccatiOptimum::solve(&task).unwrap();
    // p(s) = q sinh(γs) / (γ cosh(γs) − a sinh(γs)), γ = √(a² + b²q/r), s = T − t.
    let gamma = (a * a + b * b * q / r).sqrt();
    let p = |s: f64| q * (gamma * s).sinh() / (gamma * (gamma * s).cosh() - a * (gamma * s).sinh());
    assert!((riccati.cost - p(1.5)).abs() < 1e-9, "{} vs {}", riccati.cost, p(1.5));
    for &t in &[0.0, 0.4, 1.0, 1.5] {
        let k = riccati.gain(t)[(0, 0)];
        assert!((k + b / r * p(1.5 - t)).abs() < 1e-6, "t = {t}: {k}");
    }
}

#[test]
fn riccati_optimum_is_below_every_static_gain_including_the_best() {
    let task = LqrTask::random(5, 3, 8).unwrap();
    let riccati = RiccatiOptimum::solve(&task).unwrap();
    let best = StaticOptimum::solve(&task, &riccati).unwrap();
    assert!(riccati.cost <= best.cost, "{} vs {}", riccati.cost, best.cost);
    assert!(best.cost < task.zero_cost());
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut candidates = vec![DMatrix::zeros(3, 5), riccati.gain(0.0), riccati.gain(0.5), riccati.gain(0.9)];
    for _ in 0..20 {
        let noise = DMatrix::from_fn(3, 5, |_, _| {
            let z: f64 = StandardNormal.sample(&mut rng);
            0.3 * z
        });
        candidates.push(&best.gain + noise);
    }
    for k in &candidates {
        let cost = linear_policy_cost(&task, k);
        assert!(riccati.cost <= cost + 1e-9, "{} > {cost}", riccati.cost);
        assert!(best.cost <= cost + 1e-7 * cost, "best static {} > {cost}", best.cost);
    }
    // A minimum, not a point the staged search stopped at early: no small step lowers the
    // closed-form cost beyond its own rounding.
    for _ in 0..10 {
        let d = DMatrix::from_fn(3, 5, |_, _| StandardNormal.sample(&mut rng)) * 1e-4;
        for k in [&best.gain + &d, &best.gain - &d] {
            let cost = linear_policy_cost(&task, &k);
            assert!(cost >= best.cost * (1.0 - 1e-10), "{cost} < {}", best.cost);
        }
    }
}

#[test]
fn certainty_equivalence_with_the_true_model_attains_the_optimum() {
    let task = LqrTask::random(4, 2, 1).unwrap();
    let riccati = RiccatiOptimum::solve(&task).unwrap();
    let ce = CertaintyEquivalentGain::new(&task.q, &task.r, task.horizon, &task.a, &task.b).unwrap();
    let cost = ce.true_cost(&task).unwrap();
    assert!((cost - riccati.cost).abs() < 1e-6 * riccati.cost, "{cost} vs {}", riccati.cost);
    let wrong = CertaintyEquivalentGain::new(&task.q, &task.r, task.horizon, &(&task.a * 0.5), &task.b).unwrap();
    assert!(wrong.true_cost(&task).unwrap() > riccati.cost * (1.0 + 1e-6));
}

#[test]
fn default_tasks_are_hard_enough_to_need_control() {
    for (n, m) in [(8, 8), (16, 4)] {
        let task = LqrTask::random(n, m, 0).unwrap();
        let optimum = RiccatiOptimum::solve(&task).unwrap().cost;
        assert!(task.zero_cost() / optimum > 2.0, "({n}, {m}): J(0)/J* = {}", task.zero_cost() / optimum);
    }
}

/// x' = Ax + Bu, u' = 0, c' = xᵀQx + uᵀRu: one held control, integrated.
struct HeldControl<'a>(&'a LqrTask);

impl timeless_core::ode::OdeSystem for HeldControl<'_> {
    fn dim(&self) -> usize {
        self.0.n() + self.0.m() + 1
    }
    fn rhs(&mut self, _t: f64, y: &[f64], d: &mut [f64]) {
        let (n, m) = (self.0.n(), self.0.m());
        let (x, u) = (&y[..n], &y[n..n + m]);
        d[..n].copy_from_slice(&self.0.derivative(x, u));
        d[n..n + m].fill(0.0);
        d[n + m] = self.0.stage_cost(x, u);
    }
}

#[test]
fn sampled_data_cost_matches_integration_and_tends_to_the_continuous_cost() {
    let task = LqrTask::random(3, 2, 4).unwrap();
    let k = RiccatiOptimum::solve(&task).unwrap().gain(0.5) * 0.5;
    // Interval 0.4 over T = 1: two full intervals and a clipped one of 0.2, integrated exactly.
    let mut expected = 0.0;
    for i in 0..3 {
        let mut x = DVector::zeros(3);
        x[i] = 1.0;
        let mut t = 0.0;
        for len in [0.4, 0.4, 0.2] {
            let u = &k * &x;
            let mut y: Vec<f64> = x.iter().chain(u.iter()).cloned().chain([0.0]).collect();
            integrate(
                &mut HeldControl(&task),
                &SolveOptions::dopri5(1e-12, 1e-14),
                t,
                t + len,
                &mut y,
                &mut NoObserver,
            )
            .unwrap();
            expected += y[5];
            x = DVector::from_column_slice(&y[..3]);
            t += len;
        }
    }
    let got = timeless_core::lqr::sampled_data_cost(&task, &k, 0.4).unwrap();
    assert!((got - expected).abs() < 1e-8 * expected, "{got} vs {expected}");
    let continuous = linear_policy_cost(&task, &k);
    let gaps: Vec<f64> = [0.02, 0.01, 0.005]
        .iter()
        .map(|&h| (timeless_core::lqr::sampled_data_cost(&task, &k, h).unwrap() - continuous).abs())
        .collect();
    assert!(gaps[1] < 0.6 * gaps[0] && gaps[2] < 0.6 * gaps[1], "first-order convergence: {gaps:?}");
}

#[test]
fn riccati_matches_the_hamiltonian_exponential_on_a_non_symmetric_task() {
    // A transpose error in the Riccati right-hand side (AP instead of AᵀP, BᵀP instead of PB …)
    // is invisible on symmetric or scalar tasks. Here A is far from symmetric, n = 4 > m = 2,
    // and R is not a multiple of the identity; the reference is independent of the ODE solver:
    // [X; Y](t) = exp(−H (T − t)) [I; 0] with H = [[A, −BR⁻¹Bᵀ], [−Q, −Aᵀ]], P(t) = Y X⁻¹.
    let a = DMatrix::from_row_slice(
        4,
        4,
        &[
            0.2, 1.5, 0.0, -0.7, //
            -0.3, 0.1, 2.0, 0.0, //
            0.0, 0.0, -0.4, 1.1, //
            0.9, 0.0, 0.0, 0.3,
        ],
    );
    let b = DMatrix::from_row_slice(4, 2, &[1.0, 0.0, 0.5, -0.2, 0.0, 0.0, 0.0, 1.3]);
    let q = DMatrix::from_row_slice(
        4,
        4,
        &[
            2.0, 0.3, 0.0, 0.0, //
            0.3, 1.0, 0.1, 0.0, //
            0.0, 0.1, 0.5, 0.0, //
            0.0, 0.0, 0.0, 1.5,
        ],
    );
    let r = DMatrix::from_row_slice(2, 2, &[0.4, 0.1, 0.1, 0.9]);
    let horizon = 1.2;
    let task = LqrTask::new(a.clone(), b.clone(), q.clone(), r.clone(), horizon).unwrap();
    let riccati = RiccatiOptimum::solve(&task).unwrap();
    let s = &b * r.clone().try_inverse().unwrap() * b.transpose();
    let mut h = DMatrix::zeros(8, 8);
    h.view_mut((0, 0), (4, 4)).copy_from(&a);
    h.view_mut((0, 4), (4, 4)).copy_from(&(-&s));
    h.view_mut((4, 0), (4, 4)).copy_from(&(-&q));
    h.view_mut((4, 4), (4, 4)).copy_from(&(-a.transpose()));
    let p_at = |t: f64| {
        let mut end = DMatrix::zeros(8, 4);
        end.view_mut((0, 0), (4, 4)).fill_with_identity();
        let xy = (&h * -(horizon - t)).exp() * end;
        xy.rows(4, 4) * xy.rows(0, 4).into_owned().try_inverse().unwrap()
    };
    let p0 = p_at(0.0);
    assert!((&riccati.p0 - &p0).norm() < 1e-8 * p0.norm(), "P(0):\n{}\nvs\n{p0}", riccati.p0);
    assert!((riccati.cost - p0.trace()).abs() < 1e-8 * p0.trace());
    let r_inv_bt = r.try_inverse().unwrap() * b.transpose();
    for t in [0.3, 0.8] {
        let k = -&r_inv_bt * p_at(t);
        assert!((riccati.gain(t) - &k).norm() < 1e-6 * k.norm(), "K({t}):\n{}\nvs\n{k}", riccati.gain(t));
    }
}

#[test]
fn the_riccati_solution_stays_symmetric_on_an_unstable_plant_over_a_long_horizon() {
    use timeless_core::sim::plants::{linearise, CartPole};
    let cost = CartPole::balancing_task().cost;
    let (a, b) = linearise(&CartPole::default(), &[0.0; 4], &[0.0]);
    let task = LqrTask::new(a.clone(), b.clone(), cost.q.clone(), cost.r.clone(), 10.0).unwrap();
    let p = RiccatiOptimum::solve(&task).unwrap().p0;
    // Without care the antisymmetric part grew with the open loop: 27 % of P here.
    assert!((&p - p.transpose()).amax() <= 1e-12 * p.amax(), "{p}");
    // Ten seconds is long past the closed loop's settling: P(0) solves the algebraic equation.
    let r_inv = cost.r.clone().try_inverse().unwrap();
    let residual = a.transpose() * &p + &p * &a - &p * &b * r_inv * b.transpose() * &p + &cost.q;
    assert!(residual.amax() < 1e-6 * p.amax(), "residual {residual}");
}
