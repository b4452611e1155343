//! The environment measured through a sensor: the controller's state is the estimator's, and
//! what the sensor never measures is estimated, not leaked from the simulator.

use std::sync::Arc;

use timeless_core::estimate::{Estimation, FilterConfig, Sensor, SmootherModel};
use timeless_core::eval::rollout::RolloutEvaluator;
use timeless_core::learner::{Learner, LearnerConfig, Method};
use timeless_core::model::Dynamics;
use timeless_core::policy::ControlLaw;
use timeless_core::sim::environment::{Environment, EpisodeSeeds};
use timeless_core::sim::intervals::{IntervalDistribution, IntervalKind};
use timeless_core::sim::plants::{FieldDynamics, FieldSimulator, Pendulum};
use timeless_core::sim::simulator::Simulator;

fn angle_only(sigma: f64) -> Estimation {
    Estimation {
        sensor: Sensor::new(2, vec![0], vec![sigma], vec![true, false]).unwrap(),
        config: FilterConfig::new(2, 1e-3),
        prior_noise: vec![1e-6, 200.0],
        rates: vec![(0, 1)],
        smoother: SmootherModel::Prior,
        adaptive_noise: false,
    }
}

/// The RMS error of the rate the controller knew after the first second, and the rate's RMS,
/// on an episode under random torques, the estimator predicting with `model` (or its prior).
fn rate_error(model: Option<&dyn Dynamics>) -> (f64, f64) {
    let sim = FieldSimulator::pendulum_swingup(Pendulum::default(), 0);
    let mut env = Environment::from_simulator(Box::new(sim)).with_estimation(angle_only(0.005)).unwrap();
    let intervals = IntervalDistribution::new(IntervalKind::Uniform, 0.02, 2.0).unwrap();
    let law = ControlLaw::zero(2, 1);
    let samples = env.rollout(EpisodeSeeds::all(3), 0, &intervals, &law, 2.0, model).unwrap();
    assert!(samples.iter().all(|s| s.measured.as_ref().is_some_and(|y| y.len() == 1)));
    let late: Vec<_> = samples.iter().filter(|s| s.t >= 1.0).collect();
    // ẋ[0] is the true rate; x[1] is what the controller knew of it.
    let errors: Vec<f64> = late.iter().map(|s| s.x[1] - s.xdot[0]).collect();
    let rms = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt();
    let spread = (late.iter().map(|s| s.xdot[0] * s.xdot[0]).sum::<f64>() / late.len() as f64).sqrt();
    assert!(errors.iter().all(|e| *e != 0.0), "the rate is estimated, never the simulator's own");
    (rms, spread)
}

#[test]
fn from_the_angle_alone_the_controller_knows_the_rate_by_estimate() {
    // The true model: the rate follows from the angles (measured: 0.0074 of 0.87 rad/s).
    let truth = FieldDynamics::new(Arc::new(Pendulum::default()));
    let (rms, spread) = rate_error(Some(&truth));
    assert!(rms < 0.05 * spread, "true model: rate RMS error {rms} against its own RMS {spread}");
    // The model-free prior knows only kinematics: under random torques it lags (measured 0.40).
    let (rms, spread) = rate_error(None);
    assert!(rms < 0.6 * spread, "prior: rate RMS error {rms} against its own RMS {spread}");
}

#[test]
fn a_sensor_of_another_dimension_is_refused() {
    let sim = FieldSimulator::pendulum_swingup(Pendulum::default(), 0);
    let mut estimation = angle_only(0.01);
    estimation.sensor = Sensor::full(3, 0.01).unwrap();
    assert!(Environment::from_simulator(Box::new(sim)).with_estimation(estimation).is_err());
}

#[test]
fn with_adaptive_noise_the_learner_takes_the_filters_process_noise_from_its_models_error() {
    let sim = FieldSimulator::pendulum_swingup(Pendulum::default(), 0);
    let judge = RolloutEvaluator::of_simulator(&sim);
    let task = sim.spec().clone();
    let intervals = IntervalDistribution::new(IntervalKind::Uniform, 0.02, 2.0).unwrap();
    let estimation = Estimation {
        sensor: Sensor::new(2, vec![0, 1], vec![0.02], vec![true, false]).unwrap(),
        adaptive_noise: true,
        ..angle_only(0.02)
    };
    let fixed = estimation.config.process_noise.clone();
    let mut config = LearnerConfig::for_task(Method::Ct, intervals, &task);
    config.policy_steps = 5;
    config.estimation = Some(estimation.clone());
    let mut learner = Learner::new(config, task).unwrap();
    let mut env = Environment::from_simulator(Box::new(sim)).with_estimation(estimation).unwrap();
    let noise = |l: &Learner| l.config().estimation.as_ref().unwrap().config.process_noise.clone();
    learner.run_episode(&mut env, &judge, EpisodeSeeds::all(1)).unwrap();
    assert_eq!(noise(&learner), fixed, "no model before the first fit: nothing to measure");
    learner.run_episode(&mut env, &judge, EpisodeSeeds::all(1)).unwrap();
    let adapted = noise(&learner);
    assert_ne!(adapted, fixed);
    assert!(adapted.iter().all(|q| q.is_finite() && *q >= 1e-6), "{adapted:?}");
}
