//! The learners on small tasks: CT learns under inconsistent intervals; bad input is a typed error.

use timeless_core::learner::{GradientMethod, Learner, LearnerConfig, Method, StartStates, StepBudget};
use timeless_core::lqr::{LqrTask, RiccatiOptimum};
use timeless_core::model::{ReplayBuffer, Transition};
use timeless_core::sim::environment::{Environment, EpisodeSeeds};
use timeless_core::sim::intervals::{IntervalDistribution, IntervalKind};
use timeless_core::CoreError;

fn learn(method: Method, err: f64, episodes: usize, seed: u64) -> (Vec<f64>, f64) {
    let task = LqrTask::random(4, 2, seed).unwrap();
    let optimum = RiccatiOptimum::solve(&task).unwrap().cost;
    let intervals = IntervalDistribution::new(IntervalKind::Uniform, 0.01, err).unwrap();
    let mut config = LearnerConfig::new(method, intervals);
    config.seed = seed;
    let mut learner = Learner::new(config, task.task_spec(0.01).unwrap()).unwrap();
    let mut env = Environment::new(task.clone());
    let ratios = (0..episodes)
        .map(|_| learner.run_episode(&mut env, &task, EpisodeSeeds::all(seed)).unwrap().eval_cost / optimum)
        .collect();
    (ratios, optimum)
}

#[test]
fn ct_learner_reaches_the_optimum_within_20_episodes_at_e2() {
    let (ratios, _) = learn(Method::Ct, 2.0, 20, 3);
    let best = ratios.iter().cloned().fold(f64::INFINITY, f64::min);
    assert!(best <= 1.1, "eval/optimum over episodes: {ratios:?}");
    assert!(ratios[0] > *ratios.last().unwrap(), "it must improve: {ratios:?}");
}

#[test]
fn same_seed_same_learning_curve() {
    assert_eq!(learn(Method::Ct, 2.0, 3, 5).0, learn(Method::Ct, 2.0, 3, 5).0);
    assert_eq!(learn(Method::Dt, 1.5, 3, 5).0, learn(Method::Dt, 1.5, 3, 5).0);
}

#[test]
fn every_method_runs_and_improves_on_doing_nothing() {
    for method in [Method::Ct, Method::Dt, Method::Ce] {
        let task = LqrTask::random(4, 2, 1).unwrap();
        let zero = task.zero_cost();
        let (ratios, optimum) = learn(method, 1.0, 5, 1);
        assert!(ratios.last().unwrap() * optimum < zero, "{method:?}: {ratios:?}");
    }
}

#[test]
fn backprop_learner_matches_the_adjoint_learner() {
    let task = LqrTask::random(3, 2, 2).unwrap();
    let intervals = IntervalDistribution::new(IntervalKind::Uniform, 0.02, 2.0).unwrap();
    let mut curves = Vec::new();
    for gradient in [GradientMethod::Adjoint, GradientMethod::Backprop] {
        let mut config = LearnerConfig::new(Method::Ct, intervals);
        config.gradient = gradient;
        config.tolerances.rtol = 1e-9;
        config.tolerances.atol = 1e-11;
        let mut learner = Learner::new(config, task.task_spec(0.01).unwrap()).unwrap();
        let mut env = Environment::new(task.clone());
        curves.push(
            (0..3)
                .map(|_| learner.run_episode(&mut env, &task, EpisodeSeeds::all(2)).unwrap().eval_cost)
                .collect::<Vec<_>>(),
        );
    }
    for (a, b) in curves[0].iter().zip(&curves[1]) {
        assert!((a - b).abs() < 1e-4 * a, "{curves:?}");
    }
}

#[test]
fn observed_intervals_span_the_configured_range_and_samples_hold_the_previous_command() {
    let task = LqrTask::random(2, 1, 0).unwrap();
    let mut env = Environment::new(task);
    let intervals = IntervalDistribution::new(IntervalKind::Uniform, 0.01, 2.0).unwrap();
    let law = timeless_core::policy::ControlLaw::zero(2, 1);
    let samples = env.rollout(EpisodeSeeds::all(1), 0, &intervals, &law, 1.0, None).unwrap();
    let hs: Vec<f64> = samples.windows(2).map(|w| w[1].t - w[0].t).collect();
    assert_eq!(samples[0].t, 0.0);
    assert!(1.0 - samples.last().unwrap().t <= 0.02, "deliveries cover [0, T)");
    let (lo, hi) = hs.iter().fold((f64::INFINITY, 0.0f64), |(a, b), &h| (a.min(h), b.max(h)));
    assert!(lo >= 0.005 && hi <= 0.02, "{lo} {hi}");
    assert!(hi / lo > 3.0, "spread max/min = {} (e² = 4)", hi / lo);
    // The plant is sampled before it applies the answer to the sample: u_applied(k) = command(k − 1).
    assert_eq!(samples[0].u_applied, vec![0.0]);
    for w in samples.windows(2) {
        assert_eq!(Some(&w[1].u_applied), w[0].command.as_ref());
    }
    let again = env.rollout(EpisodeSeeds::all(1), 0, &intervals, &law, 1.0, None).unwrap();
    assert_eq!(samples, again, "an episode is a function of its seeds and index");
}

#[test]
fn bad_input_is_a_typed_error_never_a_panic() {
    assert!(matches!(LqrTask::random(0, 2, 0), Err(CoreError::InvalidDimension { field: "n", .. })));
    assert!(matches!(LqrTask::random(2, 0, 0), Err(CoreError::InvalidDimension { field: "m", .. })));
    assert!(matches!(
        IntervalDistribution::new(IntervalKind::Uniform, 0.0, 1.0),
        Err(CoreError::InvalidParameter { field: "dt", .. })
    ));
    assert!(matches!(
        IntervalDistribution::new(IntervalKind::Uniform, -0.01, 1.0),
        Err(CoreError::InvalidParameter { field: "dt", .. })
    ));
    assert!(matches!(
        IntervalDistribution::new(IntervalKind::Uniform, 0.01, 0.5),
        Err(CoreError::InvalidParameter { field: "err", .. })
    ));
    assert!(matches!(
        IntervalDistribution::new(IntervalKind::Uniform, f64::NAN, 1.0),
        Err(CoreError::InvalidParameter { field: "dt", .. })
    ));
    assert!("gaussian".parse::<IntervalKind>().is_err());
    assert!("pg".parse::<Method>().is_err());
    let mut buffer = ReplayBuffer::new(2, 1);
    let good =
        Transition { t: 0.0, h: 0.01, x: vec![1.0, 2.0], u: vec![0.5], xdot: vec![0.0, 1.0], x_next: vec![1.0, 2.0] };
    buffer.push(good.clone()).unwrap();
    let nan = Transition { xdot: vec![f64::NAN, 0.0], ..good.clone() };
    assert!(matches!(buffer.push(nan), Err(CoreError::NonFinite { field: "transition.xdot" })));
    let inf = Transition { u: vec![f64::INFINITY], ..good.clone() };
    assert!(matches!(buffer.push(inf), Err(CoreError::NonFinite { .. })));
    let short = Transition { x: vec![1.0], ..good };
    assert!(matches!(buffer.push(short), Err(CoreError::InvalidDimension { .. })));
    assert_eq!(buffer.len(), 1);
    let mut config = LearnerConfig::new(Method::Ct, IntervalDistribution::consistent(0.01).unwrap());
    config.batch = 0;
    let task = LqrTask::random(2, 1, 0).unwrap();
    assert!(matches!(
        Learner::new(config, task.task_spec(0.01).unwrap()),
        Err(CoreError::InvalidDimension { field: "batch", .. })
    ));
}

/// The cart-pole's true linearisation from K = 0: with the damping homotopy the policy step
/// reaches the LQR gain's neighbourhood; plain Adam stalls at gains that never balance it.
#[test]
fn annealing_a_damping_stabilises_an_unstable_plant_from_zero_gain() {
    use rand::SeedableRng;
    use timeless_core::gradient::AdjointGradient;
    use timeless_core::learner::PolicyStep;
    use timeless_core::model::AffineModel;
    use timeless_core::ode::{PiController, SolveOptions, StepControl, DOPRI5};
    use timeless_core::policy::{LinearPolicy, Policy};
    use timeless_core::sim::plants::{infinite_horizon_gain, linearise, CartPole};
    let task = CartPole::balancing_task();
    let (a, b) = linearise(&CartPole::default(), &[0.0; 4], &[0.0]);
    let reference = infinite_horizon_gain(&a, &b, &task.cost, 10.0).unwrap();
    let model = AffineModel::new(a, b);
    let mut pi = PiController::new(1e-6, 1e-8);
    pi.max_steps = 10_000;
    let opts = SolveOptions { tableau: &DOPRI5, control: StepControl::Adaptive(pi) };
    let learn = |anneal: bool| {
        let mut policy = LinearPolicy::zeros(4, 1, false).unwrap();
        let mut step = PolicyStep::new(Box::new(AdjointGradient::new(opts)), 4, 0.3);
        step.anneal = anneal;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let mut cost = 0.0;
        for episode in 0..10 {
            cost = step
                .improve(
                    &model,
                    &mut policy,
                    &task,
                    StartStates::task(&task),
                    StepBudget { batch: 8, steps: 50, lr: 0.3 / (1.0 + episode as f64 / 30.0) },
                    &mut rng,
                )
                .unwrap();
        }
        (cost, policy.params().to_vec())
    };
    let (annealed, gain) = learn(true);
    let (plain, _) = learn(false);
    assert!(annealed < 0.2, "annealed model cost {annealed}, gain {gain:?}");
    assert!(plain > 10.0 * annealed, "plain Adam reached {plain} (annealed {annealed})");
    // The pole-angle gain approaches the LQR gain's.
    assert!(gain[1] > 0.5 * reference[(0, 1)], "{gain:?} vs {reference}");
}

#[test]
fn a_reference_trained_on_the_true_dynamics_improves_on_doing_nothing_and_the_best_run_is_kept() {
    use timeless_core::eval::rollout::RolloutEvaluator;
    use timeless_core::eval::Evaluate;
    use timeless_core::learner::{train_on_true_dynamics, ModelKind, TrainedReference};
    use timeless_core::sim::plants::{FieldSimulator, Pendulum};
    let sim = |seed| FieldSimulator::pendulum_swingup(Pendulum::default(), seed);
    let judge = RolloutEvaluator::of_simulator(&sim(0));
    let zero = judge.references().unwrap().zero_cost.unwrap();
    let intervals = IntervalDistribution::consistent(0.02).unwrap();
    let config = LearnerConfig::swingup(intervals, ModelKind::Affine);
    let runs: Vec<TrainedReference> =
        (0..2).map(|seed| train_on_true_dynamics(sim(seed), &judge, &config, seed, 3).unwrap()).collect();
    for run in &runs {
        assert!(run.cost < 0.9 * zero, "{run:?} against doing nothing {zero}");
        assert!(run.episode < 3);
    }
    let best = TrainedReference::best(&runs).unwrap();
    assert_eq!(best.cost, runs.iter().map(|r| r.cost).fold(f64::INFINITY, f64::min));
    // Known dynamics need a policy step: CE has none.
    let ce = LearnerConfig { method: Method::Ce, ..config };
    assert!(train_on_true_dynamics(sim(0), &judge, &ce, 0, 1).is_err());
}

/// The pendulum swing-up at e = 2 (seed `seed`): its judge, environment, `method`'s swing-up
/// defaults and the task.
fn pendulum_swingup(
    method: Method,
    seed: u64,
) -> (timeless_core::eval::rollout::RolloutEvaluator, Environment, LearnerConfig, timeless_core::sim::task::TaskSpec) {
    use timeless_core::sim::plants::{FieldSimulator, Pendulum};
    use timeless_core::sim::simulator::Simulator;
    let sim = FieldSimulator::pendulum_swingup(Pendulum::default(), seed);
    let judge = timeless_core::eval::rollout::RolloutEvaluator::of_simulator(&sim);
    let task = sim.spec().clone();
    let env = Environment::from_simulator(Box::new(sim));
    let intervals = IntervalDistribution::new(IntervalKind::Uniform, 0.02, 2.0).unwrap();
    let config = LearnerConfig::for_task(method, intervals, &task);
    (judge, env, config, task)
}

#[test]
fn ce_on_a_neural_model_plans_with_its_linearisation_at_the_goal_and_resumes_exactly() {
    use timeless_core::learner::ModelKind;
    use timeless_core::policy::ControlLaw;
    let seed = 4;
    let (judge, mut env, mut config, task) = pendulum_swingup(Method::Ce, seed);
    assert_eq!(config.model, ModelKind::Ensemble { members: 5, hidden: 32 }, "the swing-up's CE plans on the ensemble");
    config.model = ModelKind::Ensemble { members: 2, hidden: 16 };
    config.fit_steps = 200;
    config.seed = seed;
    let mut learner = Learner::new(config.clone(), task.clone()).unwrap();
    for _ in 0..2 {
        learner.run_episode(&mut env, &judge, EpisodeSeeds::all(seed)).unwrap();
    }
    let gains = |law: ControlLaw| match law {
        ControlLaw::TimeVarying { gains, .. } => gains,
        ControlLaw::Feedback(_) => panic!("CE publishes a time-varying gain"),
    };
    let planned = gains(learner.control_law());
    // The gain is the model's linearisation's, not the affine regression's.
    let snapshot = learner.snapshot();
    let (a, _) = snapshot.ce_linearisation.clone().expect("CE on a neural model keeps its (A, B)");
    assert_ne!(a, learner.model().wx().as_slice().to_vec());
    assert!(planned.iter().all(|k| k.iter().all(|v| v.is_finite())) && planned[0].amax() > 0.0);
    let mut resumed = Learner::new(config, task).unwrap();
    resumed.resume(snapshot, learner.buffer().items().to_vec()).unwrap();
    assert_eq!(gains(resumed.control_law()), planned);
}

/// One-step DT's neural model after one episode, on new data from its own next policy: it
/// predicts the next state better than persistence. Judged by the median of three seeds: the
/// next policy can lead outside one episode's data (measured: seed 1 of 8 at 1.74, the other
/// seven 0.35–0.42 of persistence's error).
#[test]
fn one_step_dt_on_a_neural_model_fits_the_one_step_change_and_predicts_better_than_persistence() {
    use timeless_core::learner::{one_step_changes, transitions_with, Derivatives, ModelKind};
    let mut errors = Vec::new();
    for seed in 1..=3 {
        let (judge, mut env, mut config, task) = pendulum_swingup(Method::Dt, seed);
        assert_eq!(config.model, ModelKind::Ensemble { members: 5, hidden: 32 }, "one-step DT plans on the ensemble");
        config.model = ModelKind::Ensemble { members: 2, hidden: 16 };
        config.policy_steps = 20;
        config.seed = seed;
        let mut learner = Learner::new(config.clone(), task).unwrap();
        let first = learner.run_episode(&mut env, &judge, EpisodeSeeds::all(seed)).unwrap();
        assert!(first.eval_cost.is_finite() && first.model_spread.is_none(), "no fit before the first episode");
        // New data, before the model has seen it: x_k + g(x_k, u_k) against x_{k+1} ≈ x_k.
        let law = learner.control_law();
        let samples = env.rollout(EpisodeSeeds::all(seed + 1), 1, &config.intervals, &law, 1.0, None).unwrap();
        let fresh = transitions_with(&samples, Method::Dt, Derivatives::Exact, &[]);
        errors.push(learner.prediction_error(&fresh).unwrap());
        assert!(learner.model_spread(&fresh).is_some_and(|s| s > 0.0));
        let changes = one_step_changes(&fresh[..1]);
        assert_eq!(changes[0].xdot[0], fresh[0].x_next[0] - fresh[0].x[0]);
    }
    let mut sorted = errors.clone();
    sorted.sort_by(f64::total_cmp);
    assert!(sorted[1] < 0.5, "relative one-step errors {errors:?}");
}

/// When the selection keeps the deployed policy, the policy the steps trained stays the
/// candidate the next episode's steps go on from, and a snapshot carries it (and the clip's
/// running norm): a resumed learner continues bit for bit.
#[test]
fn a_policy_the_selection_rejected_stays_the_candidate_and_resumes_exactly() {
    use timeless_core::learner::ModelKind;
    let seed = 2;
    let (judge, mut env, mut config, task) = pendulum_swingup(Method::Ct, seed);
    assert!(config.select_policy, "the swing-up selects its policy");
    config.model = ModelKind::Ensemble { members: 2, hidden: 16 };
    config.fit_steps = 200;
    config.policy_steps = 20;
    config.policy_threads = 1;
    config.seed = seed;
    let mut learner = Learner::new(config.clone(), task.clone()).unwrap();
    let mut kept = None;
    for episode in 0..12 {
        let before = learner.policy().params().to_vec();
        learner.run_episode(&mut env, &judge, EpisodeSeeds::all(seed + episode)).unwrap();
        if learner.last_tally().is_some_and(|t| t.kept_previous == 1) {
            kept = Some((episode, before));
            break;
        }
        assert!(learner.snapshot().candidate.is_none(), "accepted: no candidate");
    }
    let (episode, before) = kept.expect("a rejection within 12 episodes");
    let snapshot = learner.snapshot();
    assert_eq!(snapshot.params, before, "the deployed policy is the one before the episode");
    let candidate = snapshot.candidate.clone().expect("the rejected policy is kept");
    assert_ne!(candidate, before);
    let mut resumed = Learner::new(config, task).unwrap();
    resumed.resume(snapshot, learner.buffer().items().to_vec()).unwrap();
    let (_, mut env_resumed, _, _) = pendulum_swingup(Method::Ct, seed);
    let next = EpisodeSeeds::all(seed + episode + 1);
    let (a, b) = (
        learner.run_episode(&mut env, &judge, next).unwrap(),
        resumed.run_episode(&mut env_resumed, &judge, next).unwrap(),
    );
    assert_eq!(a.eval_cost, b.eval_cost);
    assert_eq!(learner.snapshot(), resumed.snapshot());
}

#[test]
fn a_fleet_update_takes_one_episodes_policy_steps_or_one_per_robot_and_decays_with_robot_episodes() {
    use timeless_core::learner::FleetSteps;
    let single = LearnerConfig::new(Method::Ct, IntervalDistribution::consistent(0.01).unwrap());
    let per_update = LearnerConfig { fleet_steps: FleetSteps::PerUpdate, ..single.clone() }.for_fleet(4);
    assert_eq!(per_update.policy_steps, single.policy_steps);
    assert_eq!(per_update.lr_decay_episodes, single.lr_decay_episodes / 4.0);
    let per_robot = single.clone().for_fleet(4);
    assert_eq!(per_robot.policy_steps, 4 * single.policy_steps);
    assert_eq!(per_robot.lr_decay_episodes, single.lr_decay_episodes / 4.0);
    assert_eq!(single.clone().for_fleet(1), single, "a fleet of one is the single robot's learner");
}
