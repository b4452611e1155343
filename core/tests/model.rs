//! Model regression: exact recovery from clean data, and the prior in unexcited directions.

use nalgebra::{DMatrix, DVector};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use timeless_core::lqr::{LqrTask, ZohStep};
use timeless_core::model::{FitMethod, LinearRegression, MlpFit, Prior, ReplayBuffer, Transition};

/// The ensemble the tests fit: 32 units, 2000 Adam steps of 128 at 0.01, seed 7.
const ENSEMBLE_FIT: MlpFit = MlpFit { hidden: 32, steps: 2000, batch: 128, lr: 0.01, seed: 7 };

fn buffer(task: &LqrTask, h: f64, samples: usize, excite: usize, seed: u64) -> ReplayBuffer {
    let (n, m) = (task.n(), task.m());
    let zoh = ZohStep::new(task, h).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut normal = || -> f64 { StandardNormal.sample(&mut rng) };
    let mut buf = ReplayBuffer::new(n, m);
    for _ in 0..samples {
        // Only the first `excite` state coordinates ever move in the data.
        let x = DVector::from_fn(n, |i, _| if i < excite { normal() } else { 0.0 });
        let u = DVector::from_fn(m, |_, _| normal());
        let xdot = &task.a * &x + &task.b * &u;
        let x_next = zoh.apply(&x, &u);
        buf.push(Transition {
            t: 0.0,
            h,
            x: x.as_slice().to_vec(),
            u: u.as_slice().to_vec(),
            xdot: xdot.as_slice().to_vec(),
            x_next: x_next.as_slice().to_vec(),
        })
        .unwrap();
    }
    buf
}

#[test]
fn ridge_and_adam_recover_a_linear_model_from_clean_data() {
    let task = LqrTask::random(4, 2, 3).unwrap();
    let buf = buffer(&task, 0.01, 200, 4, 1);
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut ridge = LinearRegression::new(4, 2, false, FitMethod::Ridge { lambda: 1e-9 }, Prior::Zero).unwrap();
    let model = ridge.fit(&buf, |t| &t.xdot, &mut rng).unwrap();
    assert!((model.wx() - &task.a).amax() < 1e-6 && (model.wu() - &task.b).amax() < 1e-6);
    let mut adam =
        LinearRegression::new(4, 2, false, FitMethod::Adam { steps: 3000, batch: 64, lr: 0.05 }, Prior::Zero).unwrap();
    let model = adam.fit(&buf, |t| &t.xdot, &mut rng).unwrap();
    assert!((model.wx() - &task.a).amax() < 0.02, "{}", (model.wx() - &task.a).amax());
}

#[test]
fn one_step_models_keep_unexcited_states_persistent() {
    let task = LqrTask::random(6, 2, 4).unwrap();
    let buf = buffer(&task, 0.01, 300, 3, 2);
    let fit = |prior| {
        let mut reg = LinearRegression::new(6, 2, false, FitMethod::Ridge { lambda: 1e-6 }, prior).unwrap();
        reg.fit(&buf, |t| &t.x_next, &mut ChaCha8Rng::seed_from_u64(0)).unwrap()
    };
    let identity = fit(Prior::Identity);
    let zero = fit(Prior::Zero);
    let unexcited = |m: &DMatrix<f64>| m.view((3, 3), (3, 3)).into_owned();
    // Columns of the unexcited states: no data, so the prior decides.
    assert!((unexcited(identity.wx()) - DMatrix::<f64>::identity(3, 3)).amax() < 1e-9);
    assert!(unexcited(zero.wx()).amax() < 1e-9);
    // Where there is data both agree with the exact discretisation.
    let phi = ZohStep::new(&task, 0.01).unwrap().phi;
    for model in [&identity, &zero] {
        assert!((model.wx().columns(0, 3) - phi.columns(0, 3)).amax() < 1e-6);
    }
}

/// Transitions of the true cart-pole field at random states in a box (velocities ±`speed`).
fn cartpole_items(count: usize, speed: f64, seed: u64) -> Vec<Transition> {
    use timeless_core::sim::plants::{CartPole, VectorField};
    let plant = CartPole::default();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut uniform = |a: f64| a * (2.0 * rand::Rng::random::<f64>(&mut rng) - 1.0);
    (0..count)
        .map(|_| {
            let x = vec![uniform(1.0), uniform(speed), uniform(3.0), uniform(speed)];
            let u = vec![uniform(10.0)];
            let mut xdot = vec![0.0; 4];
            plant.f(&x, &u, &mut xdot);
            Transition { t: 0.0, h: 0.02, x: x.clone(), u, xdot, x_next: x }
        })
        .collect()
}

/// Three members of 32 units on the cart-pole's (sin θ, cos θ), fitted on `train`.
fn cartpole_ensemble(train: &[Transition]) -> (timeless_core::model::EnsembleFit, timeless_core::model::Ensemble) {
    let periodic = [false, false, true, false];
    let mut fit = timeless_core::model::EnsembleFit::new(3, 4, 1, &periodic, ENSEMBLE_FIT).unwrap();
    let ensemble = fit.fit(train, &mut ChaCha8Rng::seed_from_u64(2)).unwrap();
    (fit, ensemble)
}

#[test]
fn an_ensemble_learns_the_cart_pole_and_disagrees_where_it_has_no_data() {
    use timeless_core::model::EnsembleFit;
    let periodic = [false, false, true, false];
    let train = cartpole_items(1500, 1.0, 1);
    let (mut fit, ensemble) = cartpole_ensemble(&train);
    assert_eq!(ensemble.members().len(), 3);
    // Held-out states like the data: the mean prediction is close and the members agree.
    let near = cartpole_items(300, 1.0, 3);
    let mean = ensemble.mean_predictions(&near);
    let (mut err, mut norm) = (0.0, 0.0);
    for (tr, p) in near.iter().zip(&mean) {
        err += tr.xdot.iter().zip(p).map(|(a, b)| (a - b).powi(2)).sum::<f64>();
        norm += tr.xdot.iter().map(|a| a * a).sum::<f64>();
    }
    assert!((err / norm).sqrt() < 0.05, "relative error {}", (err / norm).sqrt());
    let spread_near = ensemble.spread(&near).unwrap();
    // Velocities five times anything seen: the members part ways.
    let far = cartpole_items(300, 5.0, 4);
    let spread_far = ensemble.spread(&far).unwrap();
    assert!(spread_far > 3.0 * spread_near, "near {spread_near}, far {spread_far}");
    // Bootstrap and initialisation differ per member: their predictions are not identical.
    let one = timeless_core::model::predictions_of(&ensemble.members()[0], &near[..1]);
    let two = timeless_core::model::predictions_of(&ensemble.members()[1], &near[..1]);
    assert_ne!(one, two);
    // The fit resumes from its states exactly.
    let mut resumed = EnsembleFit::new(3, 4, 1, &periodic, ENSEMBLE_FIT).unwrap();
    resumed.set_states(fit.states()).unwrap();
    let a = fit.fit(&train[..200], &mut ChaCha8Rng::seed_from_u64(5)).unwrap();
    let b = resumed.fit(&train[..200], &mut ChaCha8Rng::seed_from_u64(5)).unwrap();
    assert_eq!(a.mean_predictions(&near[..3]), b.mean_predictions(&near[..3]));
    assert!(resumed.set_states(fit.states()[..2].to_vec()).is_err(), "one state per member");
}

#[test]
fn a_neural_models_jacobians_match_central_differences_and_at_the_top_are_near_the_plants() {
    use timeless_core::model::{jacobians, mean_jacobians, predictions_of, Dynamics};
    use timeless_core::sim::plants::{linearise, CartPole};
    let (_, ensemble) = cartpole_ensemble(&cartpole_items(1500, 1.0, 1));
    let member = &ensemble.members()[0];
    let f = |x: &[f64], u: &[f64]| {
        let item = Transition { t: 0.0, h: 0.02, x: x.to_vec(), u: u.to_vec(), xdot: vec![0.0; 4], x_next: x.to_vec() };
        predictions_of(member, &[item]).remove(0)
    };
    let (x, u) = ([0.3, -0.2, 0.7, 0.1], [1.5]);
    let (a, b) = jacobians(member, &x, &u);
    let eps = 1e-6;
    for j in 0..5 {
        let (mut xp, mut xm, mut up, mut um) = (x, x, u, u);
        if j < 4 {
            xp[j] += eps;
            xm[j] -= eps;
        } else {
            up[0] += eps;
            um[0] -= eps;
        }
        let (plus, minus) = (f(&xp, &up), f(&xm, &um));
        for i in 0..4 {
            let fd = (plus[i] - minus[i]) / (2.0 * eps);
            let exact = if j < 4 { a[(i, j)] } else { b[(i, 0)] };
            assert!((fd - exact).abs() <= 1e-6 * (1.0 + fd.abs()), "∂f{i}/∂z{j}: {exact} vs {fd}");
        }
    }
    // At the top (data all around it) the members' mean linearisation is near the plant's:
    // within 20 % (measured 0.116 here; predictions within 5 % do not give slopes within 5 %).
    let members: Vec<&dyn Dynamics> = ensemble.members().iter().map(|m| m as &dyn Dynamics).collect();
    let (am, bm) = mean_jacobians(&members, &[0.0; 4], &[0.0]);
    let (at, bt) = linearise(&CartPole::default(), &[0.0; 4], &[0.0]);
    let rel = ((&am - &at).norm() + (&bm - &bt).norm()) / (at.norm() + bt.norm());
    assert!(rel < 0.2, "relative error of (A, B) at the top: {rel}\n{am}{at}{bm}{bt}");
}
