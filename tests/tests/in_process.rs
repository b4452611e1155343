//! The stack and the in-process experiments run the same code: with the same seeds (and no
//! latency or drops), a sim-time stack and core's learner give the same eval curve, bit for bit.

use timeless_core::learner::{Learner, LearnerConfig, Method};
use timeless_core::lqr::LqrTask;
use timeless_core::sim::environment::{Environment, EpisodeSeeds};
use timeless_core::sim::intervals::{IntervalDistribution, IntervalKind};
use timeless_e2e::*;

const EPISODES: usize = 6;

fn in_process(method: Method) -> Vec<f64> {
    in_process_with(method, |_| {}, |env| env)
}

/// small_stack's run in process (task and plant seed 3, perception 1, controller 2, learner 3),
/// with the learner's configuration and the environment adjusted as the stack's flags do.
fn in_process_with(
    method: Method,
    configure: impl FnOnce(&mut LearnerConfig),
    environment: impl FnOnce(Environment) -> Environment,
) -> Vec<f64> {
    let task = LqrTask::random(4, 2, 3).unwrap();
    let intervals = IntervalDistribution::new(IntervalKind::Uniform, 0.01, 2.0).unwrap();
    let mut config = LearnerConfig::new(method, intervals);
    config.seed = 3;
    configure(&mut config);
    let mut learner = Learner::new(config, task.task_spec(0.01).unwrap()).unwrap();
    let mut env = environment(Environment::new(task.clone()));
    let seeds = EpisodeSeeds { plant: 3, perception: 1, controller: 2 };
    (0..EPISODES).map(|_| learner.run_episode(&mut env, &task, seeds).unwrap().eval_cost).collect()
}

#[test]
fn a_sim_time_stack_and_the_in_process_learner_give_the_same_curve_bit_for_bit() {
    let (dir, ns) = scratch("inproc");
    for (method, name) in [(Method::Ct, "ct"), (Method::Dt, "dt"), (Method::Ce, "ce")] {
        let file =
            write_launch(&dir, &small_stack(&format!("inproc-{name}"), Clock::Sim).set("learner", "method", name));
        let runs = dir.join(format!("runs-{name}"));
        run_to_end(&file, &format!("{ns}-{name}"), &runs, &["--episodes", &EPISODES.to_string()]);
        assert_eq!(curve(&runs), in_process(method), "{name}: the stack and the in-process learner differ");
    }
}

#[test]
fn through_a_latency_pipeline_the_stack_and_the_in_process_learner_agree_on_data_and_scores() {
    use timeless_core::eval::Evaluate;
    use timeless_core::sim::latency::Pipeline;
    use timeless_core::sim::latency::{DeliveryPolicy, LatencyDistribution};
    let (dir, ns) = scratch("inproc-pipeline");
    let episodes = 5;
    for (method, name) in [(Method::Ct, "ct"), (Method::Dt, "dt")] {
        // Jittered capture, up to three frames in flight, overtaken ones dropped.
        let spec = small_stack(&format!("inproc-pipeline-{name}"), Clock::Sim)
            .set("perception", "latency_dist", "uniform:0,0.03")
            .set("perception", "delivery", "freshest")
            .set("learner", "method", name);
        let runs = dir.join(format!("runs-{name}"));
        run_to_end(&write_launch(&dir, &spec), &format!("{ns}-{name}"), &runs, &["--episodes", &episodes.to_string()]);

        let task = LqrTask::random(4, 2, 3).unwrap();
        let capture = IntervalDistribution::new(IntervalKind::Uniform, 0.01, 2.0).unwrap();
        let latency = LatencyDistribution::parse("uniform:0,0.03").unwrap();
        let pipeline = Pipeline { capture: capture.clone(), latency, delivery: DeliveryPolicy::Freshest };
        let mut config = LearnerConfig::new(method, IntervalDistribution::consistent(0.01).unwrap());
        config.seed = 3;
        let mut learner = Learner::new(config, task.task_spec(0.01).unwrap()).unwrap();
        let mut env = Environment::new(task.clone()).with_pipeline(pipeline.clone());
        let seeds = EpisodeSeeds { plant: 3, perception: 1, controller: 2 };
        let expected: Vec<f64> =
            (0..episodes).map(|_| learner.run_episode(&mut env, &task, seeds).unwrap().eval_cost).collect();
        assert_eq!(curve(&runs), expected, "{name}: the stack collected other data through the pipeline");

        // The plant's score of the final policy under latency is the in-process one, bit for bit.
        let run = run_record(&runs);
        let last = &run.episodes[episodes - 1];
        let model = method.fits_derivative().then(|| learner.model());
        let score = task.under_latency(&learner.control_law(), &pipeline, model.as_ref()).unwrap();
        assert_eq!(last.latency, Some(score), "{name}: the plant's score is not the in-process one");
        assert!(score.cost > score.no_latency.unwrap(), "{name}: up to 30 ms of latency costs: {score:?}");
    }
}

#[test]
fn with_measurement_noise_the_stack_and_the_in_process_learner_still_agree_bit_for_bit() {
    let (dir, ns) = scratch("inproc-noise");
    let spec = small_stack("inproc-noise", Clock::Sim).set("perception", "obs_noise", 0.05);
    let runs = dir.join("runs");
    run_to_end(&write_launch(&dir, &spec), &ns, &runs, &["--episodes", &EPISODES.to_string()]);
    let noisy = in_process_with(Method::Ct, |_| {}, |env| env.with_observation_noise(0.05));
    assert_eq!(curve(&runs), noisy, "the stack's noise is not the in-process noise");
    assert_ne!(noisy, in_process(Method::Ct), "the noise changed nothing");
    assert_eq!(run_record(&runs).obs_noise, Some(0.05));
}

/// Runs small_stack with the learner's `derivatives` and returns its curve, after checking that
/// results.json records the choice; the in-process twin is [`in_process_derivatives`].
fn stack_with_derivatives(tag: &str, derivatives: timeless_core::learner::Derivatives) -> Vec<f64> {
    let (dir, ns) = scratch(tag);
    let spec = small_stack(tag, Clock::Sim).set("learner", "derivatives", derivatives.name());
    let runs = dir.join("runs");
    run_to_end(&write_launch(&dir, &spec), &ns, &runs, &["--episodes", &EPISODES.to_string()]);
    assert_eq!(run_record(&runs).derivatives.as_deref(), Some(derivatives.name()));
    curve(&runs)
}

fn in_process_derivatives(derivatives: timeless_core::learner::Derivatives) -> Vec<f64> {
    in_process_with(Method::Ct, |config| config.derivatives = derivatives, |env| env)
}

#[test]
fn with_finite_difference_labels_the_stack_and_the_in_process_learner_agree_bit_for_bit() {
    use timeless_core::learner::Derivatives;
    let fd = in_process_derivatives(Derivatives::Fd);
    assert_eq!(
        stack_with_derivatives("inproc-fd", Derivatives::Fd),
        fd,
        "the learner node built other finite-difference transitions"
    );
    assert_ne!(fd, in_process(Method::Ct), "finite differences changed nothing");
}

#[test]
fn from_timestamped_states_alone_the_stack_and_the_in_process_learner_agree_bit_for_bit() {
    use timeless_core::learner::Derivatives;
    let none = in_process_derivatives(Derivatives::StatesOnly);
    assert_eq!(
        stack_with_derivatives("inproc-none", Derivatives::StatesOnly),
        none,
        "the learner node fitted another model from the states"
    );
    assert_ne!(
        none,
        in_process_derivatives(Derivatives::Fd),
        "trajectory matching changed nothing over finite differences"
    );
}
