//! The stack and the in-process experiments run the same code: with the same seeds (and no
//! latency or drops), a sim-time stack and core's learner give the same eval curve, bit for bit.

use timeless_core::environment::{Environment, EpisodeSeeds};
use timeless_core::intervals::{IntervalDistribution, IntervalKind};
use timeless_core::learner::{Learner, LearnerConfig, Method};
use timeless_core::lqr::LqrTask;
use timeless_e2e::*;

const EPISODES: usize = 6;

fn in_process(method: Method) -> Vec<f64> {
    // small_stack's seeds: task and plant 3, perception 1, controller 2, learner 3.
    let task = LqrTask::random(4, 2, 3).unwrap();
    let intervals = IntervalDistribution::new(IntervalKind::Uniform, 0.01, 2.0).unwrap();
    let mut config = LearnerConfig::new(method, intervals);
    config.seed = 3;
    let mut learner = Learner::new(config, task.task_spec(0.01).unwrap()).unwrap();
    let mut env = Environment::new(task);
    let seeds = EpisodeSeeds { plant: 3, perception: 1, controller: 2 };
    (0..EPISODES).map(|_| learner.run_episode(&mut env, seeds).unwrap().eval_cost).collect()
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
