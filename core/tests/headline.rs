//! The paper's headline behaviour on a small task, fast: CT is unaffected by the interval
//! spread e, DT matches CT at e = 1 and breaks at e = 2.

use timeless_core::environment::{Environment, EpisodeSeeds};
use timeless_core::intervals::{IntervalDistribution, IntervalKind};
use timeless_core::learner::{Learner, LearnerConfig, Method};
use timeless_core::lqr::{LqrTask, RiccatiOptimum};

/// Final eval/J* after `episodes` on the (n, m) task of `seed` at spread e.
fn final_ratio(method: Method, n: usize, m: usize, err: f64, episodes: usize, seed: u64) -> f64 {
    let task = LqrTask::random(n, m, seed).unwrap();
    let optimum = RiccatiOptimum::solve(&task).unwrap().cost;
    let intervals = IntervalDistribution::new(IntervalKind::Uniform, 0.01, err).unwrap();
    let mut config = LearnerConfig::new(method, intervals);
    config.seed = seed;
    let mut learner = Learner::new(config, task.task_spec(0.01).unwrap()).unwrap();
    let mut env = Environment::new(task);
    let mut last = f64::NAN;
    for _ in 0..episodes {
        last = learner.run_episode(&mut env, EpisodeSeeds::all(seed)).unwrap().eval_cost / optimum;
    }
    last
}

#[test]
fn ct_is_unaffected_by_e_and_one_step_dt_matches_it_at_e1_and_breaks_at_e2() {
    // (24, 4), task seed 0, 15 episodes, exact ẋ labels (today's information pattern).
    let (n, m, episodes) = (24, 4, 15);
    let ct: Vec<f64> = [1.0, 1.5, 2.0].iter().map(|&e| final_ratio(Method::Ct, n, m, e, episodes, 0)).collect();
    let dt1 = final_ratio(Method::Dt, n, m, 1.0, episodes, 0);
    let dt2 = final_ratio(Method::Dt, n, m, 2.0, episodes, 0);
    eprintln!("CT at e = 1, 1.5, 2: {ct:?}; DT at e = 1: {dt1}, at e = 2: {dt2}");
    for r in &ct[1..] {
        assert!((r / ct[0] - 1.0).abs() < 0.01, "CT moved with e: {ct:?}");
    }
    assert!((dt1 / ct[0] - 1.0).abs() < 0.02, "at e = 1 DT is CT's equal: {dt1} vs {}", ct[0]);
    assert!(dt2 > 1.5 * ct[2], "at e = 2 one-step DT breaks: {dt2} vs CT {}", ct[2]);
}
