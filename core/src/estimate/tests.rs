use std::sync::Arc;

use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::*;
use crate::estimate::Sensor;
use crate::model::AffineModel;
use crate::ode::{integrate, NoObserver, SolveOptions, Tolerances};
use crate::sim::plants::{FieldDynamics, Pendulum, VectorField};
use crate::sim::seeds::measure;

/// The double integrator ẍ = u with position measured: its Kalman filter has a closed form.
fn double_integrator() -> AffineModel {
    AffineModel::new(
        DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, 0.0]),
        DMatrix::from_column_slice(2, 1, &[0.0, 1.0]),
    )
}

fn config(n: usize, q: &[f64]) -> FilterConfig {
    FilterConfig { process_noise: q.to_vec(), ..FilterConfig::new(n, 0.0) }
}

#[test]
fn on_a_linear_gaussian_system_it_is_the_kalman_filter_in_closed_form() {
    let (q, sigma) = (0.3, 0.05);
    let sensor = Sensor::new(2, vec![0], vec![sigma], vec![]).unwrap();
    let mut cfg = config(2, &[0.0, q]);
    cfg.gate = 1e3;
    cfg.initial_std = vec![2.0, 2.0];
    let model = double_integrator();
    let mut ekf = Ekf::new(sensor, cfg, 1).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let (mut t, mut x, mut p) = (0.0, DVector::from_vec(vec![0.0, 0.0]), DMatrix::zeros(2, 2));
    for k in 0..200 {
        let y = (k as f64 * 0.05).sin() + rng.random_range(-0.1..0.1);
        let u = rng.random_range(-1.0..1.0);
        if k == 0 {
            assert_eq!(ekf.measure(&model, t, &[y]).unwrap(), Outcome::Initialised);
            x[0] = y;
            p = DMatrix::from_diagonal(&DVector::from_vec(vec![sigma * sigma, 4.0]));
        } else {
            assert_eq!(ekf.measure(&model, t, &[y]).unwrap(), Outcome::Updated);
            // Update with H = [1 0], R = σ².
            let s = p[(0, 0)] + sigma * sigma;
            let gain = DVector::from_vec(vec![p[(0, 0)] / s, p[(1, 0)] / s]);
            x += &gain * (y - x[0]);
            let i_kh = DMatrix::identity(2, 2) - &gain * DMatrix::from_row_slice(1, 2, &[1.0, 0.0]);
            p = &i_kh * &p * i_kh.transpose() + &gain * gain.transpose() * (sigma * sigma);
        }
        let belief = ekf.belief().unwrap();
        assert!((&belief.x - &x).amax() < 1e-9, "step {k}: {} vs {x}", belief.x);
        assert!((&belief.p - &p).amax() < 1e-9 * p.amax().max(1.0), "step {k}: {} vs {p}", belief.p);
        // The next interval, with u applied from the capture on: Φ, Γu and Qd in closed form.
        ekf.command(t, &[u]);
        let dt = rng.random_range(0.005..0.04);
        let phi = DMatrix::from_row_slice(2, 2, &[1.0, dt, 0.0, 1.0]);
        x = &phi * &x + DVector::from_vec(vec![dt * dt / 2.0, dt]) * u;
        let qd = DMatrix::from_row_slice(2, 2, &[dt.powi(3) / 3.0, dt * dt / 2.0, dt * dt / 2.0, dt]) * q;
        p = &phi * &p * phi.transpose() + qd;
        t += dt;
    }
}

#[test]
fn at_a_fixed_interval_a_random_walks_variance_reaches_its_riccati_fixed_point() {
    // ẋ = w, y = x + v: the prior variance P⁻ solves P⁻ = P⁻r/(P⁻ + r) + qΔ.
    let (q, r, dt): (f64, f64, f64) = (0.5, 0.01, 0.02);
    let model = AffineModel::new(DMatrix::zeros(1, 1), DMatrix::zeros(1, 1));
    let mut ekf = Ekf::new(Sensor::full(1, r.sqrt()).unwrap(), config(1, &[q]), 1).unwrap();
    for k in 0..400 {
        ekf.measure(&model, k as f64 * dt, &[0.0]).unwrap();
    }
    let posterior = ekf.belief().unwrap().p[(0, 0)];
    let prior = (q * dt + (q * q * dt * dt + 4.0 * q * dt * r).sqrt()) / 2.0;
    assert!((posterior - prior * r / (prior + r)).abs() < 1e-12, "{posterior}");
}

/// The pendulum's true motion under a pumping torque, sampled at U[dt/2, 2dt] intervals.
fn pendulum_run(seconds: f64, seed: u64) -> Vec<(f64, Vec<f64>, f64)> {
    let plant = Pendulum::default();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut t, mut x) = (0.0, vec![std::f64::consts::PI - 0.3, 0.0]);
    let mut out = Vec::new();
    struct Held<'a>(&'a Pendulum, f64);
    impl crate::ode::OdeSystem for Held<'_> {
        fn dim(&self) -> usize {
            2
        }
        fn rhs(&mut self, _t: f64, y: &[f64], dydt: &mut [f64]) {
            self.0.f(y, &[self.1], dydt);
        }
    }
    while t < seconds {
        let u = 2.0 * (3.0 * t).sin();
        out.push((t, x.clone(), u));
        let dt = rng.random_range(0.01..0.04);
        let opts = SolveOptions::dopri5_at(Tolerances::SIMULATION);
        integrate(&mut Held(&plant, u), &opts, t, t + dt, &mut x, &mut NoObserver).unwrap();
        t += dt;
    }
    out
}

/// RMS error per coordinate after `after` seconds of `ekf` on the pendulum run.
fn rms_after(ekf: &mut Ekf, model: &dyn crate::model::Dynamics, after: f64, seed: u64) -> Vec<f64> {
    let run = pendulum_run(4.0, seed);
    let (mut sum, mut count) = (vec![0.0; 2], 0.0);
    for (k, (t, x, u)) in run.iter().enumerate() {
        let y = measure(ekf.sensor(), x, seed, 0, k as u64);
        ekf.measure(model, *t, &y).unwrap();
        ekf.command(*t, &[*u]);
        if *t >= after {
            let b = ekf.belief().unwrap();
            for i in 0..2 {
                sum[i] += (b.x[i] - x[i]).powi(2);
            }
            count += 1.0;
        }
    }
    sum.iter().map(|s| (s / count).sqrt()).collect()
}

#[test]
fn with_the_true_pendulum_its_error_after_a_second_is_under_half_the_sensor_noise() {
    let sigma = 0.02;
    let model = FieldDynamics::new(Arc::new(Pendulum::default()));
    for seed in 0..3 {
        let sensor = Sensor::new(2, vec![0, 1], vec![sigma], vec![true, false]).unwrap();
        let mut ekf = Ekf::new(sensor, config(2, &[1e-6, 1e-4]), 1).unwrap();
        let rms = rms_after(&mut ekf, &model, 1.0, seed);
        assert!(rms.iter().all(|e| *e <= 0.5 * sigma), "seed {seed}: RMS {rms:?} vs σ = {sigma}");
        assert_eq!(ekf.stats().rejected, 0);
    }
}

#[test]
fn from_the_angle_alone_it_recovers_the_rate() {
    let sigma = 0.005;
    let model = FieldDynamics::new(Arc::new(Pendulum::default()));
    let sensor = Sensor::new(2, vec![0], vec![sigma], vec![true, false]).unwrap();
    let mut ekf = Ekf::new(sensor, config(2, &[1e-6, 1e-4]), 1).unwrap();
    let rms = rms_after(&mut ekf, &model, 1.0, 5);
    assert!(rms[0] <= 0.5 * sigma && rms[1] <= 0.02, "RMS {rms:?}");
}

#[test]
fn the_model_free_prior_tracks_the_pendulum_from_its_angle() {
    let sigma = 0.005;
    let prior = constant_velocity(2, 1, &[(0, 1)]).unwrap();
    let sensor = Sensor::new(2, vec![0], vec![sigma], vec![true, false]).unwrap();
    // The rate is a random walk: its intensity is the squared acceleration scale (≈ 15 rad/s²).
    let mut ekf = Ekf::new(sensor, config(2, &[1e-6, 200.0]), 1).unwrap();
    let rms = rms_after(&mut ekf, &prior, 1.0, 7);
    assert!(rms[0] <= sigma && rms[1] <= 0.5, "RMS {rms:?}");
}

#[test]
fn a_nan_a_silent_burst_and_an_outlier_are_survived_and_counted() {
    let sigma = 0.02;
    let model = FieldDynamics::new(Arc::new(Pendulum::default()));
    let sensor = Sensor::new(2, vec![0, 1], vec![sigma], vec![true, false]).unwrap();
    let mut ekf = Ekf::new(sensor, config(2, &[1e-6, 1e-4]), 1).unwrap();
    let run = pendulum_run(3.0, 11);
    let (mut worst, mut tail, mut tail_count): (f64, f64, f64) = (0.0, 0.0, 0.0);
    for (k, (t, x, u)) in run.iter().enumerate() {
        let mut y = measure(ekf.sensor(), x, 11, 0, k as u64);
        match k {
            20 => y[0] = f64::NAN,
            // Dropped: the plant goes on under the commands, the filter hears nothing.
            30..=39 => {
                ekf.command(*t, &[*u]);
                continue;
            }
            50 => y[0] += 10.0 * sigma,
            _ => {}
        }
        let outcome = ekf.measure(&model, *t, &y).unwrap();
        match k {
            20 => assert_eq!(outcome, Outcome::Skipped),
            50 => assert_eq!(outcome, Outcome::Rejected),
            _ => {}
        }
        ekf.command(*t, &[*u]);
        let b = ekf.belief().unwrap();
        let error = (b.x[0] - x[0]).abs().max((b.x[1] - x[1]).abs());
        worst = worst.max(error);
        if *t >= 2.0 {
            tail += error * error;
            tail_count += 1.0;
        }
    }
    let stats = ekf.stats();
    assert_eq!((stats.skipped, stats.rejected, stats.resets), (1, 1, 0), "{stats:?}");
    let tail = (tail / tail_count).sqrt();
    assert!(worst < 5.0 * sigma && tail <= 0.5 * sigma, "worst error {worst}, RMS over the last second {tail}");
}

#[test]
fn a_sensor_that_jumps_for_good_resets_the_filter_after_its_rejections() {
    let model = AffineModel::new(DMatrix::zeros(1, 1), DMatrix::zeros(1, 1));
    let mut ekf = Ekf::new(Sensor::full(1, 0.01).unwrap(), config(1, &[1e-6]), 1).unwrap();
    for k in 0..20 {
        ekf.measure(&model, k as f64 * 0.01, &[0.0]).unwrap();
    }
    let outcomes: Vec<Outcome> = (20..26).map(|k| ekf.measure(&model, k as f64 * 0.01, &[5.0]).unwrap()).collect();
    assert_eq!(outcomes[..4], [Outcome::Rejected; 4]);
    assert_eq!(outcomes[4], Outcome::Reset);
    assert_eq!(outcomes[5], Outcome::Updated);
    assert!((ekf.belief().unwrap().x[0] - 5.0).abs() < 1e-6);
    assert_eq!(ekf.stats().resets, 1);
}

#[test]
fn its_covariance_stays_bounded_without_measurements_of_an_unstable_mode() {
    // ẋ = 3x, nothing measured of it: P would grow as e^{6t}.
    let model = AffineModel::new(DMatrix::from_row_slice(2, 2, &[3.0, 0.0, 0.0, 0.0]), DMatrix::zeros(2, 1));
    let sensor = Sensor::new(2, vec![1], vec![0.1], vec![]).unwrap();
    let mut cfg = config(2, &[1.0, 1.0]);
    cfg.max_variance = 100.0;
    let mut ekf = Ekf::new(sensor, cfg, 1).unwrap();
    for k in 0..200 {
        ekf.measure(&model, k as f64 * 0.1, &[0.0]).unwrap();
    }
    let p = &ekf.belief().unwrap().p;
    assert!(p.iter().all(|v| v.is_finite()) && p[(0, 0)] <= 100.0 + 1e-9, "{p}");
}

#[test]
fn the_prediction_to_the_actuation_time_runs_the_commands_since_the_capture() {
    let model = double_integrator();
    let mut ekf = Ekf::new(Sensor::full(2, 1e-3).unwrap(), config(2, &[0.0, 0.0]), 1).unwrap();
    ekf.measure(&model, 1.0, &[0.5, 1.0]).unwrap();
    ekf.command(0.9, &[0.0]);
    ekf.command(1.02, &[2.0]);
    // From t = 1: 0.02 s at u = 0, then 0.03 s at u = 2.
    let x = ekf.predict_to(&model, 1.05).unwrap().unwrap();
    let (v1, p1) = (1.0, 0.5 + 0.02);
    let exact = [p1 + v1 * 0.03 + 0.03 * 0.03, v1 + 2.0 * 0.03];
    assert!((x[0] - exact[0]).abs() < 1e-9 && (x[1] - exact[1]).abs() < 1e-9, "{x} vs {exact:?}");
    assert_eq!(ekf.belief().unwrap().t, 1.0, "predicting does not move the belief");
}

#[test]
fn bad_settings_are_refused_naming_the_field() {
    let sensor = Sensor::full(2, 0.1).unwrap();
    let field = |cfg: FilterConfig| match Ekf::new(sensor.clone(), cfg, 1).unwrap_err() {
        crate::CoreError::InvalidDimension { field, .. }
        | crate::CoreError::InvalidParameter { field, .. }
        | crate::CoreError::NonFinite { field } => field,
        e => panic!("{e}"),
    };
    assert_eq!(field(FilterConfig::new(3, 0.1)), "process_noise");
    assert_eq!(field(FilterConfig { gate: 0.0, ..FilterConfig::new(2, 0.1) }), "gate");
    assert_eq!(field(FilterConfig { process_noise: vec![-1.0, 0.0], ..FilterConfig::new(2, 0.1) }), "process_noise");
    assert_eq!(field(FilterConfig { resets_after: 0, ..FilterConfig::new(2, 0.1) }), "resets_after");
    let model = double_integrator();
    let mut ekf = Ekf::new(sensor, FilterConfig::new(2, 0.1), 1).unwrap();
    assert!(ekf.measure(&model, 0.0, &[1.0]).is_err(), "a y of the wrong length");
}

#[test]
fn on_a_random_walk_the_smoother_is_the_batch_least_squares_solution() {
    // min Σ (y_k − x_k)²/r + Σ (x_{k+1} − x_k)²/(qΔ_k): a tridiagonal normal equation.
    let (q, r): (f64, f64) = (0.8, 0.04);
    let (ts, ys) = ([0.0, 0.3, 0.5, 1.2], [0.1, 0.7, 0.2, -0.4]);
    let model = AffineModel::new(DMatrix::zeros(1, 1), DMatrix::zeros(1, 1));
    let mut ekf = Ekf::new(Sensor::full(1, r.sqrt()).unwrap(), config(1, &[q]), 1).unwrap();
    let measurements: Vec<Measurement> =
        ts.iter().zip(&ys).map(|(t, y)| Measurement { t: *t, y: std::slice::from_ref(y), u: &[0.0] }).collect();
    let smoothed = smooth(&mut ekf, &model, &measurements).unwrap();
    let mut h = DMatrix::from_diagonal_element(4, 4, 1.0 / r);
    for k in 0..3 {
        let w = 1.0 / (q * (ts[k + 1] - ts[k]));
        h[(k, k)] += w;
        h[(k + 1, k + 1)] += w;
        h[(k, k + 1)] -= w;
        h[(k + 1, k)] -= w;
    }
    let b = DVector::from_iterator(4, ys.iter().map(|y| y / r));
    let covariance = h.clone().try_inverse().unwrap();
    let exact = &covariance * b;
    for k in 0..4 {
        let s = smoothed[k].as_ref().unwrap();
        assert!((s.x[0] - exact[k]).abs() < 1e-12, "k {k}: {} vs {}", s.x[0], exact[k]);
        assert!((s.p[(0, 0)] - covariance[(k, k)]).abs() < 1e-12, "k {k}: variance");
    }
}

#[test]
fn on_the_pendulum_the_smoother_beats_the_filter() {
    let sigma = 0.02;
    let model = FieldDynamics::new(Arc::new(Pendulum::default()));
    let sensor = Sensor::new(2, vec![0, 1], vec![sigma], vec![true, false]).unwrap();
    let mut ekf = Ekf::new(sensor.clone(), config(2, &[1e-6, 1e-4]), 1).unwrap();
    let run = pendulum_run(4.0, 2);
    let ys: Vec<Vec<f64>> = run.iter().enumerate().map(|(k, (_, x, _))| measure(&sensor, x, 2, 0, k as u64)).collect();
    let us: Vec<[f64; 1]> = run.iter().map(|(_, _, u)| [*u]).collect();
    let measurements: Vec<Measurement> =
        run.iter().zip(&ys).zip(&us).map(|(((t, _, _), y), u)| Measurement { t: *t, y, u }).collect();
    let mut filtered = Vec::new();
    for m in &measurements {
        ekf.measure(&model, m.t, m.y).unwrap();
        ekf.command(m.t, m.u);
        filtered.push(ekf.belief().unwrap().x.clone());
    }
    let smoothed = smooth(&mut ekf, &model, &measurements).unwrap();
    let rms = |estimates: &mut dyn Iterator<Item = DVector<f64>>| {
        let errors: Vec<f64> =
            estimates.zip(&run).flat_map(|(e, (_, x, _))| [(e[0] - x[0]).powi(2), (e[1] - x[1]).powi(2)]).collect();
        (errors.iter().sum::<f64>() / errors.len() as f64).sqrt()
    };
    let filter_rms = rms(&mut filtered.into_iter());
    let smoother_rms = rms(&mut smoothed.into_iter().map(|b| b.unwrap().x));
    // Measured: 0.65 of the filter's RMS on this run.
    assert!(smoother_rms < 0.75 * filter_rms, "smoother {smoother_rms} vs filter {filter_rms}");
}
