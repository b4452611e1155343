//! Model regression: exact recovery from clean data, and the prior in unexcited directions.

use nalgebra::{DMatrix, DVector};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use timeless_core::lqr::{LqrTask, ZohStep};
use timeless_core::model::{FitMethod, LinearRegression, Prior, ReplayBuffer, Transition};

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
