//! Every gradient against central finite differences, and the adjoint against backprop.

use nalgebra::DMatrix;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use timeless_core::gradient::{AdjointGradient, BackpropGradient, ClosedLoopCost, CostGradient, DiscreteBptt};
use timeless_core::lqr::LqrTask;
use timeless_core::model::{AffineModel, Dynamics};
use timeless_core::ode::{SolveOptions, DOPRI5, RK4};
use timeless_core::policy::{FusedStage, LinearPolicy, MlpPolicy, Policy};

fn random_matrix(rows: usize, cols: usize, rng: &mut ChaCha8Rng, std: f64) -> DMatrix<f64> {
    DMatrix::from_fn(rows, cols, |_, _| {
        let z: f64 = StandardNormal.sample(rng);
        std * z
    })
}

/// A small random problem: task (n, m), a model with a bias, batch of 3 initial states.
fn problem(n: usize, m: usize, seed: u64) -> (LqrTask, AffineModel, DMatrix<f64>) {
    let task = LqrTask::random(n, m, seed).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(seed + 100);
    let bias = random_matrix(n, 1, &mut rng, 0.3).column(0).into_owned();
    let model = AffineModel::with_bias(task.a.clone() * 0.5, task.b.clone(), bias);
    let x0 = random_matrix(n, 3, &mut rng, 1.0);
    (task, model, x0)
}

fn linear_policy(n: usize, m: usize, seed: u64) -> LinearPolicy {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut p = LinearPolicy::zeros(n, m, true).unwrap();
    for v in p.params_mut() {
        let z: f64 = StandardNormal.sample(&mut rng);
        *v = 0.3 * z;
    }
    p
}

fn mlp_policy(n: usize, m: usize, seed: u64) -> MlpPolicy {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut p = MlpPolicy::new(n, m, 5, seed).unwrap();
    for v in p.params_mut() {
        let z: f64 = StandardNormal.sample(&mut rng);
        *v = 0.4 * z;
    }
    p
}

/// J(φ) through `gradient`, and its central finite-difference gradient.
fn cost_and_fd<P: Policy + Clone>(
    task: &LqrTask,
    model: &dyn Dynamics,
    policy: &P,
    x0: &DMatrix<f64>,
    gradient: &mut dyn CostGradient,
    eps: f64,
) -> (Vec<f64>, Vec<f64>) {
    let batch = x0.ncols();
    let mut eval = |p: &P, grad: &mut [f64]| {
        let mut closed = ClosedLoopCost::new(model, p, &task.q, &task.r, batch, 1.0 / batch as f64);
        gradient.gradient(&mut closed, x0, task.horizon, grad).unwrap().cost
    };
    let np = policy.params().len();
    let mut grad = vec![0.0; np];
    eval(policy, &mut grad);
    let mut scratch = vec![0.0; np];
    let fd = (0..np)
        .map(|i| {
            let mut plus = policy.clone();
            plus.params_mut()[i] += eps;
            let mut minus = policy.clone();
            minus.params_mut()[i] -= eps;
            (eval(&plus, &mut scratch) - eval(&minus, &mut scratch)) / (2.0 * eps)
        })
        .collect();
    (grad, fd)
}

fn relative_error(a: &[f64], b: &[f64]) -> f64 {
    let diff: f64 = a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>().sqrt();
    let scale: f64 = b.iter().map(|y| y * y).sum::<f64>().sqrt().max(1e-12);
    diff / scale
}

#[test]
fn adjoint_matches_finite_differences_linear_policy() {
    let (task, model, x0) = problem(4, 2, 1);
    let policy = linear_policy(4, 2, 2);
    let mut adjoint = AdjointGradient::new(SolveOptions::dopri5(1e-12, 1e-14));
    let (grad, fd) = cost_and_fd(&task, &model, &policy, &x0, &mut adjoint, 1e-5);
    let err = relative_error(&grad, &fd);
    assert!(err < 1e-5, "relative error {err}");
}

#[test]
fn adjoint_matches_finite_differences_mlp_policy() {
    let (task, model, x0) = problem(3, 2, 3);
    let policy = mlp_policy(3, 2, 4);
    let mut adjoint = AdjointGradient::new(SolveOptions::dopri5(1e-12, 1e-14));
    let (grad, fd) = cost_and_fd(&task, &model, &policy, &x0, &mut adjoint, 1e-5);
    let err = relative_error(&grad, &fd);
    assert!(err < 1e-5, "relative error {err}");
}

#[test]
fn backprop_through_fixed_steps_matches_finite_differences() {
    let (task, model, x0) = problem(4, 3, 5);
    let policy = mlp_policy(4, 3, 6);
    for tableau in [&DOPRI5, &RK4] {
        let mut backprop = BackpropGradient::new(SolveOptions::fixed(tableau, 40));
        let (grad, fd) = cost_and_fd(&task, &model, &policy, &x0, &mut backprop, 1e-5);
        let err = relative_error(&grad, &fd);
        assert!(err < 1e-6, "{}: relative error {err}", tableau.name);
    }
}

#[test]
fn adjoint_and_backprop_agree_to_solver_tolerance() {
    let (task, model, x0) = problem(6, 3, 7);
    let policy = linear_policy(6, 3, 8);
    let batch = x0.ncols();
    for &rtol in &[1e-6, 1e-9] {
        let opts = SolveOptions::dopri5(rtol, rtol * 1e-2);
        let mut grads = Vec::new();
        let mut costs = Vec::new();
        for method in [&mut AdjointGradient::new(opts) as &mut dyn CostGradient, &mut BackpropGradient::new(opts)] {
            let mut closed = ClosedLoopCost::new(&model, &policy, &task.q, &task.r, batch, 1.0 / batch as f64);
            let mut g = vec![0.0; policy.params().len()];
            costs.push(method.gradient(&mut closed, &x0, task.horizon, &mut g).unwrap().cost);
            grads.push(g);
        }
        let err = relative_error(&grads[0], &grads[1]);
        assert!(err < 100.0 * rtol, "rtol {rtol}: adjoint vs backprop {err}");
        assert_eq!(costs[0], costs[1], "same forward solve");
    }
}

#[test]
fn discrete_bptt_matches_finite_differences() {
    let (task, _, x0) = problem(5, 2, 9);
    let mut rng = ChaCha8Rng::seed_from_u64(10);
    let one_step = AffineModel::with_bias(
        DMatrix::identity(5, 5) + random_matrix(5, 5, &mut rng, 0.05),
        random_matrix(5, 2, &mut rng, 0.1),
        random_matrix(5, 1, &mut rng, 0.01).column(0).into_owned(),
    );
    let mut bptt = DiscreteBptt::new(0.05).unwrap();
    let (grad, fd) = cost_and_fd(&task, &one_step, &linear_policy(5, 2, 11), &x0, &mut bptt, 1e-6);
    let err = relative_error(&grad, &fd);
    assert!(err < 1e-6, "relative error {err}");
    let mut bptt = DiscreteBptt::new(0.05).unwrap();
    let (grad, fd) = cost_and_fd(&task, &one_step, &mlp_policy(5, 2, 12), &x0, &mut bptt, 1e-6);
    assert!(relative_error(&grad, &fd) < 1e-6);
    assert_eq!(bptt.steps(1.0), 20);
}

/// The time at which policy VJPs are checked (a time-varying policy between its knots).
const T_CHECK: f64 = 0.37;

/// Checks a policy's VJPs with respect to input and parameters against finite differences of
/// the scalar L = Σ W ⊙ π(X) for a random cotangent W.
fn check_policy_vjp<P: Policy + Clone>(policy: &P, batch: usize) {
    let (n, m) = (policy.n_inputs(), policy.n_outputs());
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let x = random_matrix(n, batch, &mut rng, 1.0);
    let w = random_matrix(m, batch, &mut rng, 1.0);
    let mut scratch = vec![0.0; policy.scratch_len(batch)];
    let loss = |p: &P, x: &DMatrix<f64>, scratch: &mut Vec<f64>| {
        let mut u = DMatrix::zeros(m, batch);
        p.forward(T_CHECK, x.as_view(), u.as_view_mut(), scratch);
        u.component_mul(&w).sum()
    };
    let mut x_bar = DMatrix::zeros(n, batch);
    let mut p_bar = vec![0.0; policy.params().len()];
    policy.vjp(T_CHECK, x.as_view(), w.as_view(), x_bar.as_view_mut(), &mut p_bar, &mut scratch);
    let eps = 1e-6;
    let fd_p: Vec<f64> = (0..p_bar.len())
        .map(|i| {
            let (mut a, mut b) = (policy.clone(), policy.clone());
            a.params_mut()[i] += eps;
            b.params_mut()[i] -= eps;
            (loss(&a, &x, &mut scratch) - loss(&b, &x, &mut scratch)) / (2.0 * eps)
        })
        .collect();
    let fd_x: Vec<f64> = (0..n * batch)
        .map(|i| {
            let (mut a, mut b) = (x.clone(), x.clone());
            a[i] += eps;
            b[i] -= eps;
            (loss(policy, &a, &mut scratch) - loss(policy, &b, &mut scratch)) / (2.0 * eps)
        })
        .collect();
    assert!(relative_error(&p_bar, &fd_p) < 1e-5, "params: {}", relative_error(&p_bar, &fd_p));
    assert!(relative_error(x_bar.as_slice(), &fd_x) < 1e-5, "input: {}", relative_error(x_bar.as_slice(), &fd_x));
    check_forward_vjp(policy, &x, &w);
}

/// `forward_vjp` gives the bits of `forward`, a pullback that reads U, then `vjp`.
fn check_forward_vjp<P: Policy>(policy: &P, x: &DMatrix<f64>, w: &DMatrix<f64>) {
    let (n, batch) = x.shape();
    let mut scratch = vec![0.0; policy.scratch_len(batch)];
    let u_bar_of = |u: &DMatrix<f64>| w + u * 0.1;
    let mut u = DMatrix::zeros(w.nrows(), batch);
    policy.forward(T_CHECK, x.as_view(), u.as_view_mut(), &mut scratch);
    let (mut x_bar, mut p_bar) = (DMatrix::from_element(n, batch, 0.5), vec![0.0; policy.params().len()]);
    policy.vjp(T_CHECK, x.as_view(), u_bar_of(&u).as_view(), x_bar.as_view_mut(), &mut p_bar, &mut scratch);
    let (mut u_fused, mut u_bar) = (DMatrix::zeros(w.nrows(), batch), DMatrix::zeros(w.nrows(), batch));
    let (mut x_fused, mut p_fused) = (DMatrix::zeros(n, batch), vec![0.0; policy.params().len()]);
    let mut pullback = |u: nalgebra::DMatrixView<f64>,
                        mut u_bar: nalgebra::DMatrixViewMut<f64>,
                        mut x_bar: nalgebra::DMatrixViewMut<f64>| {
        u_bar.copy_from(&u_bar_of(&u.into_owned()));
        x_bar.add_scalar_mut(0.5);
    };
    scratch.fill(f64::NAN);
    let stage = FusedStage {
        u: u_fused.as_view_mut(),
        u_bar: u_bar.as_view_mut(),
        x_bar: x_fused.as_view_mut(),
        p_bar: &mut p_fused,
    };
    policy.forward_vjp(T_CHECK, x.as_view(), stage, &mut pullback, &mut scratch);
    assert_eq!(u_fused, u, "the forward pass");
    assert_eq!((x_fused, p_fused), (x_bar, p_bar), "the cotangents");
}

#[test]
fn linear_policy_vjps_match_finite_differences() {
    check_policy_vjp(&linear_policy(4, 3, 1), 5);
    let mut no_bias = LinearPolicy::zeros(4, 3, false).unwrap();
    no_bias.params_mut().copy_from_slice(&linear_policy(4, 3, 1).params()[..12]);
    check_policy_vjp(&no_bias, 2);
}

#[test]
fn mlp_policy_vjps_match_finite_differences() {
    check_policy_vjp(&mlp_policy(4, 3, 2), 5);
    check_policy_vjp(&mlp_policy(1, 1, 3), 1);
}

#[test]
fn model_vjp_matches_its_transpose() {
    let (_, model, x0) = problem(4, 2, 13);
    let mut rng = ChaCha8Rng::seed_from_u64(14);
    let u = random_matrix(2, 3, &mut rng, 1.0);
    let y_bar = random_matrix(4, 3, &mut rng, 1.0);
    let (mut x_bar, mut u_bar) = (DMatrix::zeros(4, 3), DMatrix::zeros(2, 3));
    model.vjp(x0.as_view(), u.as_view(), y_bar.as_view(), x_bar.as_view_mut(), u_bar.as_view_mut(), &mut []);
    assert!((x_bar - model.wx().transpose() * &y_bar).norm() < 1e-12);
    assert!((u_bar - model.wu().transpose() * &y_bar).norm() < 1e-12);
}

#[test]
fn dt_bptt_with_the_exact_zoh_model_converges_to_the_ct_gradient_as_dt_shrinks() {
    let task = LqrTask::random(6, 3, 21).unwrap();
    let policy = linear_policy(6, 3, 22);
    let mut rng = ChaCha8Rng::seed_from_u64(23);
    let x0 = random_matrix(6, 4, &mut rng, 1.0);
    let model = AffineModel::new(task.a.clone(), task.b.clone());
    let mut ct = vec![0.0; policy.params().len()];
    let mut closed = ClosedLoopCost::new(&model, &policy, &task.q, &task.r, 4, 0.25);
    AdjointGradient::new(SolveOptions::dopri5(1e-10, 1e-12)).gradient(&mut closed, &x0, 1.0, &mut ct).unwrap();
    let errors: Vec<f64> = [0.04, 0.02, 0.01]
        .iter()
        .map(|&dt| {
            let zoh = timeless_core::lqr::ZohStep::new(&task, dt).unwrap();
            let one_step = AffineModel::new(zoh.phi, zoh.gamma);
            let mut g = vec![0.0; ct.len()];
            let mut closed = ClosedLoopCost::new(&one_step, &policy, &task.q, &task.r, 4, 0.25);
            DiscreteBptt::new(dt).unwrap().gradient(&mut closed, &x0, 1.0, &mut g).unwrap();
            relative_error(&g, &ct)
        })
        .collect();
    // The DT objective is a left Riemann sum of the CT one: first-order convergence.
    assert!(errors[1] < 0.6 * errors[0] && errors[2] < 0.6 * errors[1], "{errors:?}");
    assert!(errors[2] < 0.1, "{errors:?}");
}

/// An MLP model fitted on a nonlinear field (ẋ = sin of a mix of x and u), so its residual is
/// far from zero.
/// An mlp model fitted on a smooth nonlinear field; with `periodic`, on φ(x) (angles as sine
/// and cosine, the affine part the ridge fit on φ(x)).
fn fitted_mlp_model(n: usize, m: usize, hidden: usize, periodic: &[bool]) -> timeless_core::model::MlpModel {
    use timeless_core::angles::AngleFeatures;
    use timeless_core::model::{ridge_on_features, MlpFit, MlpResidual, Transition};
    let mut rng = ChaCha8Rng::seed_from_u64(31);
    let items: Vec<Transition> = (0..200)
        .map(|_| {
            let x: Vec<f64> = (0..n).map(|_| StandardNormal.sample(&mut rng)).collect();
            let u: Vec<f64> = (0..m).map(|_| StandardNormal.sample(&mut rng)).collect();
            let xdot = (0..n).map(|i| (x[i] + 0.5 * u[i % m]).sin() - 0.3 * x[(i + 1) % n]).collect();
            Transition { t: 0.0, h: 0.01, x: x.clone(), u, xdot, x_next: x }
        })
        .collect();
    if periodic.is_empty() {
        let affine = AffineModel::new(random_matrix(n, n, &mut rng, 0.5), random_matrix(n, m, &mut rng, 0.5));
        let mut residual = MlpResidual::new(n, m, MlpFit { hidden, steps: 200, batch: 32, lr: 0.01, seed: 5 }).unwrap();
        return residual.fit(affine, &items, &mut rng).unwrap();
    }
    let affine = ridge_on_features(&items, &AngleFeatures::new(periodic), n, m).unwrap();
    let mut residual =
        MlpResidual::on_angles(n, m, periodic, MlpFit { hidden, steps: 200, batch: 32, lr: 0.01, seed: 5 }).unwrap();
    residual.fit(affine, &items, &mut rng).unwrap()
}

#[test]
fn mlp_model_vjps_match_finite_differences() {
    mlp_model_vjp_check(&[]);
}

#[test]
fn an_mlp_model_on_angles_has_exact_vjps_and_is_periodic_in_them() {
    mlp_model_vjp_check(&[true, false, false, true]);
    let model = fitted_mlp_model(4, 2, 6, &[true, false, false, true]);
    assert!(model.linear_part().is_none(), "not linear in x");
    let (mut y, mut shifted) = (DMatrix::zeros(4, 1), DMatrix::zeros(4, 1));
    let mut scratch = vec![0.0; model.scratch_len(1)];
    let u = DMatrix::from_column_slice(2, 1, &[0.3, -0.2]);
    let x = DMatrix::from_column_slice(4, 1, &[0.5, 0.1, -0.4, 2.0]);
    let tau = 2.0 * std::f64::consts::PI;
    let wrapped = DMatrix::from_column_slice(4, 1, &[0.5 - tau, 0.1, -0.4, 2.0 + 2.0 * tau]);
    model.forward(x.as_view(), u.as_view(), y.as_view_mut(), &mut scratch);
    model.forward(wrapped.as_view(), u.as_view(), shifted.as_view_mut(), &mut scratch);
    assert!((&y - &shifted).norm() < 1e-9, "{y} {shifted}");
}

fn mlp_model_vjp_check(periodic: &[bool]) {
    let (n, m, b) = (4, 2, 3);
    let model = fitted_mlp_model(n, m, 6, periodic);
    let mut rng = ChaCha8Rng::seed_from_u64(32);
    let x = random_matrix(n, b, &mut rng, 1.0);
    let u = random_matrix(m, b, &mut rng, 1.0);
    let y_bar = random_matrix(n, b, &mut rng, 1.0);
    let mut scratch = vec![0.0; model.scratch_len(b)];
    let (mut x_bar, mut u_bar) = (DMatrix::zeros(n, b), DMatrix::zeros(m, b));
    model.vjp(x.as_view(), u.as_view(), y_bar.as_view(), x_bar.as_view_mut(), u_bar.as_view_mut(), &mut scratch);
    // L = <Ȳ, f(X, U)>; ∂L/∂X and ∂L/∂U by central differences.
    let loss = |x: &DMatrix<f64>, u: &DMatrix<f64>, scratch: &mut Vec<f64>| {
        let mut y = DMatrix::zeros(n, b);
        model.forward(x.as_view(), u.as_view(), y.as_view_mut(), scratch);
        y.dot(&y_bar)
    };
    let eps = 1e-6;
    for (which, analytic) in [(0, &x_bar), (1, &u_bar)] {
        for k in 0..analytic.len() {
            let (mut xp, mut up, mut xm, mut um) = (x.clone(), u.clone(), x.clone(), u.clone());
            if which == 0 {
                xp[k] += eps;
                xm[k] -= eps;
            } else {
                up[k] += eps;
                um[k] -= eps;
            }
            let fd = (loss(&xp, &up, &mut scratch) - loss(&xm, &um, &mut scratch)) / (2.0 * eps);
            assert!(
                (fd - analytic[k]).abs() < 1e-6 * (1.0 + fd.abs()),
                "entry {k} of {which}: {fd} vs {}",
                analytic[k]
            );
        }
    }
}

#[test]
fn the_adjoint_through_an_mlp_model_matches_finite_differences() {
    let (n, m) = (3, 2);
    let model = fitted_mlp_model(n, m, 5, &[]);
    let task = LqrTask::random(n, m, 33).unwrap();
    let policy = linear_policy(n, m, 34);
    let mut rng = ChaCha8Rng::seed_from_u64(35);
    let x0 = random_matrix(n, 2, &mut rng, 0.5);
    let opts = SolveOptions::dopri5(1e-10, 1e-12);
    let cost_of = |p: &LinearPolicy| {
        let mut closed = ClosedLoopCost::new(&model, p, &task.q, &task.r, 2, 0.5);
        let mut grad = vec![0.0; p.params().len()];
        let report = AdjointGradient::new(opts).gradient(&mut closed, &x0, 0.5, &mut grad).unwrap();
        (report.cost, grad)
    };
    adjoint_matches_central_differences(&policy, cost_of);
}

#[test]
fn the_adjoint_of_a_set_point_cost_matches_finite_differences() {
    // g = (x − x*)ᵀQ(x − x*) + (u − u*)ᵀR(u − u*) with x*, u* away from the origin.
    let (task, model, x0) = problem(3, 2, 41);
    let cost = timeless_core::sim::task::QuadraticCost {
        periodic: Vec::new(),
        q: task.q.clone(),
        r: task.r.clone(),
        x_star: nalgebra::DVector::from_vec(vec![0.5, -0.25, 1.0]),
        u_star: nalgebra::DVector::from_vec(vec![0.3, -0.7]),
    };
    let mut policy = LinearPolicy::zeros(3, 2, true).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    for p in policy.params_mut() {
        let z: f64 = StandardNormal.sample(&mut rng);
        *p = 0.3 * z;
    }
    let opts = SolveOptions::dopri5(1e-10, 1e-12);
    let cost_of = |p: &LinearPolicy| {
        let mut closed = ClosedLoopCost::for_cost(&model, p, &cost, x0.ncols(), 1.0 / x0.ncols() as f64);
        let mut grad = vec![0.0; p.params().len()];
        let report = AdjointGradient::new(opts).gradient(&mut closed, &x0, 0.7, &mut grad).unwrap();
        (report.cost, grad)
    };
    adjoint_matches_central_differences(&policy, cost_of);
    // The set point matters: the same loop around the origin costs something else.
    let mut origin = ClosedLoopCost::new(&model, &policy, &task.q, &task.r, x0.ncols(), 1.0 / x0.ncols() as f64);
    let mut g = vec![0.0; policy.params().len()];
    let at_origin = AdjointGradient::new(opts).gradient(&mut origin, &x0, 0.7, &mut g).unwrap().cost;
    assert!((at_origin - cost_of(&policy).0).abs() > 1e-3);
}

#[test]
fn a_bounded_mlp_policy_has_exact_vjps_and_adjoint_and_stays_in_its_bounds() {
    let (task, model, x0) = problem(3, 2, 45);
    let mut policy = mlp_policy(3, 2, 46).bounded(vec![0.5, 2.0]).unwrap();
    // Large output weights: the squash is far from linear, some outputs near their bounds.
    let o = 5 * 3 + 5;
    for w in &mut policy.params_mut()[o..o + 10] {
        *w *= 4.0;
    }
    check_policy_vjp(&policy, 4);
    let mut u = DMatrix::zeros(2, x0.ncols());
    let mut scratch = vec![0.0; policy.scratch_len(x0.ncols())];
    policy.forward(0.0, (x0.clone() * 10.0).as_view(), u.as_view_mut(), &mut scratch);
    assert!(u.row(0).iter().all(|v| v.abs() < 0.5) && u.row(1).iter().all(|v| v.abs() < 2.0), "{u}");
    let mut gradient = AdjointGradient::new(SolveOptions::dopri5(1e-10, 1e-12));
    let (grad, fd) = cost_and_fd(&task, &model, &policy, &x0, &mut gradient, 1e-6);
    assert!(relative_error(&grad, &fd) < 1e-5, "{}", relative_error(&grad, &fd));
    assert!(mlp_policy(3, 2, 46).bounded(vec![1.0]).is_err(), "one bound per control");
}

#[test]
fn an_mlp_policy_reading_angles_has_exact_vjps_and_adjoint_and_is_periodic_in_them() {
    let (task, model, x0) = problem(3, 2, 47);
    let periodic = [true, false, true];
    let policy = MlpPolicy::on_angles(3, 2, 5, &periodic, 48).unwrap().bounded(vec![1.0, 2.0]).unwrap();
    let mut policy = policy;
    let len = policy.params().len();
    assert_eq!(len, 5 * 5 + 5 + 2 * 5 + 2, "W1 reads (sin, cos, x, sin, cos)");
    for (i, w) in policy.params_mut().iter_mut().enumerate() {
        *w += 0.3 * ((i as f64) * 0.7).sin();
    }
    check_policy_vjp(&policy, 4);
    let mut gradient = AdjointGradient::new(SolveOptions::dopri5(1e-10, 1e-12));
    let (grad, fd) = cost_and_fd(&task, &model, &policy, &x0, &mut gradient, 1e-6);
    assert!(relative_error(&grad, &fd) < 1e-5, "{}", relative_error(&grad, &fd));
    // θ and θ + 2π are one state to it; the plain coordinate is not periodic.
    let (mut u, mut shifted) = (DMatrix::zeros(2, 1), DMatrix::zeros(2, 1));
    let mut scratch = vec![0.0; policy.scratch_len(1)];
    let x = DMatrix::from_column_slice(3, 1, &[0.4, -0.2, 3.0]);
    let tau = 2.0 * std::f64::consts::PI;
    policy.forward(0.0, x.as_view(), u.as_view_mut(), &mut scratch);
    let wrapped = DMatrix::from_column_slice(3, 1, &[0.4 + tau, -0.2, 3.0 - tau]);
    policy.forward(0.0, wrapped.as_view(), shifted.as_view_mut(), &mut scratch);
    assert!((&u - &shifted).norm() < 1e-12, "{u} {shifted}");
    let moved = DMatrix::from_column_slice(3, 1, &[0.4, -0.2 + tau, 3.0]);
    policy.forward(0.0, moved.as_view(), shifted.as_view_mut(), &mut scratch);
    assert!((&u - &shifted).norm() > 1e-3);
    assert!(MlpPolicy::on_angles(3, 2, 5, &[true], 0).is_err(), "one flag per coordinate");
}

#[test]
fn the_adjoint_of_a_cost_with_angles_matches_finite_differences() {
    // Two of three coordinates are angles: they enter by their chord 2 sin(Δ/2), with states
    // far from the set point (beyond ±π) where the chord and the difference part ways.
    let (task, model, _) = problem(3, 2, 43);
    let mut cost = timeless_core::sim::task::QuadraticCost::at_origin(task.q.clone(), task.r.clone());
    cost.x_star = nalgebra::DVector::from_vec(vec![0.2, 0.0, -0.4]);
    cost.periodic = vec![true, false, true];
    let x0 = DMatrix::from_column_slice(3, 2, &[3.0, 0.5, -2.5, 4.0, -1.0, 1.5]);
    let policy = linear_policy(3, 2, 44);
    let opts = SolveOptions::dopri5(1e-10, 1e-12);
    let cost_of = |p: &LinearPolicy| {
        let mut closed = ClosedLoopCost::for_cost(&model, p, &cost, x0.ncols(), 0.5);
        let mut grad = vec![0.0; p.params().len()];
        let report = AdjointGradient::new(opts).gradient(&mut closed, &x0, 0.6, &mut grad).unwrap();
        (report.cost, grad)
    };
    adjoint_matches_central_differences(&policy, cost_of);
    // The angles matter: the same loop with every coordinate plain costs something else.
    let mut plain = cost.clone();
    plain.periodic.clear();
    let mut closed = ClosedLoopCost::for_cost(&model, &policy, &plain, x0.ncols(), 0.5);
    let mut g = vec![0.0; policy.params().len()];
    let plain_cost = AdjointGradient::new(opts).gradient(&mut closed, &x0, 0.6, &mut g).unwrap().cost;
    assert!((plain_cost - cost_of(&policy).0).abs() > 1e-2, "{plain_cost}");
}

/// Every parameter's adjoint derivative against central differences of the cost (step 1e-6).
fn adjoint_matches_central_differences(policy: &LinearPolicy, cost_of: impl Fn(&LinearPolicy) -> (f64, Vec<f64>)) {
    let (_, grad) = cost_of(policy);
    for k in 0..grad.len() {
        let (mut plus, mut minus) = (policy.clone(), policy.clone());
        plus.params_mut()[k] += 1e-6;
        minus.params_mut()[k] -= 1e-6;
        let fd = (cost_of(&plus).0 - cost_of(&minus).0) / 2e-6;
        assert!((fd - grad[k]).abs() < 1e-5 * (1.0 + fd.abs()), "param {k}: fd {fd} vs adjoint {}", grad[k]);
    }
}

#[test]
fn time_varying_linear_policy_vjps_match_finite_differences() {
    use timeless_core::policy::TvLinearPolicy;
    // 5 knots on [0, 1]: T_CHECK = 0.37 lies between the second and third.
    let mut policy = TvLinearPolicy::zeros(4, 3, 5, 1.0).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    for p in policy.params_mut() {
        *p = StandardNormal.sample::<ChaCha8Rng>(&mut rng);
    }
    check_policy_vjp(&policy, 3);
}

#[test]
fn adjoint_and_backprop_match_finite_differences_for_a_time_varying_gain() {
    use timeless_core::policy::TvLinearPolicy;
    // The gain depends on t: the adjoint must evaluate the policy's VJP at the backward time.
    let (task, model, x0) = problem(4, 2, 1);
    let mut policy = TvLinearPolicy::zeros(4, 2, 4, task.horizon).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    for p in policy.params_mut() {
        let z: f64 = StandardNormal.sample(&mut rng);
        *p = 0.5 * z - 0.3;
    }
    let mut adjoint = AdjointGradient::new(SolveOptions::dopri5(1e-12, 1e-14));
    let (grad, fd) = cost_and_fd(&task, &model, &policy, &x0, &mut adjoint, 1e-5);
    assert!(relative_error(&grad, &fd) < 1e-5, "adjoint: {}", relative_error(&grad, &fd));
    // Fixed steps: backprop is then the exact gradient of the discrete solve, stage times included.
    let mut backprop = BackpropGradient::new(SolveOptions::fixed(&DOPRI5, 40));
    let (grad, fd) = cost_and_fd(&task, &model, &policy, &x0, &mut backprop, 1e-5);
    assert!(relative_error(&grad, &fd) < 1e-5, "backprop: {}", relative_error(&grad, &fd));
}

#[test]
fn an_mlp_with_time_as_an_input_has_exact_vjps_and_adjoint() {
    let (task, model, x0) = problem(3, 2, 3);
    let mut policy = MlpPolicy::with_time(3, 2, 5, task.horizon, 4).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(14);
    for v in policy.params_mut() {
        let z: f64 = StandardNormal.sample(&mut rng);
        *v = 0.4 * z;
    }
    check_policy_vjp(&policy, 3);
    let mut adjoint = AdjointGradient::new(SolveOptions::dopri5(1e-12, 1e-14));
    let (grad, fd) = cost_and_fd(&task, &model, &policy, &x0, &mut adjoint, 1e-5);
    assert!(relative_error(&grad, &fd) < 1e-5, "adjoint: {}", relative_error(&grad, &fd));
    // The time weights are the last h parameters and they matter.
    let n_params = policy.params().len();
    assert_eq!(n_params, 5 * 3 + 5 + 2 * 5 + 2 + 5);
    assert!(grad[n_params - 5..].iter().any(|g| g.abs() > 1e-6), "t/T changed nothing: {grad:?}");
}

/// The whitened problem's cost and pulled-back gradient against the plain closed loop's:
/// a model with a bias, damped, a biased linear policy, a dense Q.
#[test]
fn a_whitened_closed_loop_gives_the_plain_cost_and_gradient() {
    use timeless_core::cost::QuadraticCost;
    use timeless_core::gradient::WhitenedProblem;
    use timeless_core::model::DampedDynamics;
    let (task, model, x0) = problem(5, 2, 3);
    let policy = linear_policy(5, 2, 4);
    let cost = QuadraticCost::at_origin(task.q.clone(), task.r.clone());
    let sigma = 0.7;
    let opts = SolveOptions::dopri5(1e-12, 1e-14);
    let batch = x0.ncols();
    let damped = DampedDynamics { inner: &model, sigma };
    let mut plain = vec![0.0; policy.params().len()];
    let mut closed = ClosedLoopCost::for_cost(&damped, &policy, &cost, batch, 1.0 / batch as f64);
    let plain_cost = AdjointGradient::new(opts).gradient(&mut closed, &x0, task.horizon, &mut plain).unwrap().cost;
    let w = WhitenedProblem::new(&model, sigma, &policy, &cost, &x0).expect("applies").unwrap();
    assert!(w.cost.q == DMatrix::identity(5, 5) && w.x0 != x0, "the problem moved to z = Lᵀx");
    let mut white = vec![0.0; policy.params().len()];
    let mut closed = ClosedLoopCost::for_cost(&*w.model, &w.policy, &w.cost, batch, 1.0 / batch as f64);
    let white_cost = AdjointGradient::new(opts).gradient(&mut closed, &w.x0, task.horizon, &mut white).unwrap().cost;
    w.pull_back(&mut white);
    assert!((white_cost - plain_cost).abs() < 1e-9 * plain_cost, "{white_cost} vs {plain_cost}");
    let err = relative_error(&white, &plain);
    assert!(err < 1e-8, "relative error {err}");
}

/// Where whitening does not apply it says so: a network policy, angles, a set point, Q not
/// positive definite.
#[test]
fn whitening_applies_only_to_a_linear_policy_and_a_positive_definite_cost_at_the_origin() {
    use timeless_core::cost::QuadraticCost;
    use timeless_core::gradient::WhitenedProblem;
    let (task, model, x0) = problem(4, 2, 5);
    let linear = linear_policy(4, 2, 6);
    let cost = QuadraticCost::at_origin(task.q.clone(), task.r.clone());
    assert!(WhitenedProblem::new(&model, 0.0, &linear, &cost, &x0).is_some());
    assert!(WhitenedProblem::new(&model, 0.0, &mlp_policy(4, 2, 7), &cost, &x0).is_none());
    let angles = QuadraticCost { periodic: vec![true, false, false, false], ..cost.clone() };
    assert!(WhitenedProblem::new(&model, 0.0, &linear, &angles, &x0).is_none());
    let mut away = cost.clone();
    away.x_star[0] = 1.0;
    assert!(WhitenedProblem::new(&model, 0.0, &linear, &away, &x0).is_none());
    let mut singular = cost.clone();
    singular.q[(0, 0)] = 0.0;
    singular.q.row_mut(0).fill(0.0);
    singular.q.column_mut(0).fill(0.0);
    assert!(WhitenedProblem::new(&model, 0.0, &linear, &singular, &x0).is_none());
}

/// The linear policy's VJP reads Kᵀ from a cache: a change of the parameters must reach it.
#[test]
fn a_linear_policys_vjp_follows_its_parameters_after_they_change() {
    let mut policy = linear_policy(4, 2, 8);
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let (x, u_bar) = (random_matrix(4, 3, &mut rng, 1.0), random_matrix(2, 3, &mut rng, 1.0));
    let vjp = |p: &LinearPolicy| {
        let (mut x_bar, mut p_bar) = (DMatrix::zeros(4, 3), vec![0.0; p.params().len()]);
        p.vjp(0.0, x.as_view(), u_bar.as_view(), x_bar.as_view_mut(), &mut p_bar, &mut []);
        x_bar
    };
    let before = vjp(&policy);
    policy.params_mut()[0] += 1.0;
    let fresh = LinearPolicy::from_gain(&DMatrix::from_column_slice(2, 4, &policy.params()[..8])).unwrap();
    let after = vjp(&policy);
    assert_ne!(after, before, "the VJP still used the old K");
    assert_eq!(after, vjp(&fresh), "the VJP uses the new K");
}
