//! The paper's headline behaviour on a small task, fast: CT is unaffected by the interval
//! spread e, DT matches CT at e = 1 and breaks at e = 2.

use timeless_core::learner::{Derivatives, Learner, LearnerConfig, Method};
use timeless_core::lqr::{LqrTask, RiccatiOptimum};
use timeless_core::sim::environment::{Environment, EpisodeSeeds};
use timeless_core::sim::intervals::{IntervalDistribution, IntervalKind};

/// Final eval/J* after `episodes` on the (n, m) task of `seed` at spread e.
fn final_ratio(method: Method, n: usize, m: usize, err: f64, episodes: usize, seed: u64) -> f64 {
    final_ratio_with(method, Derivatives::Exact, n, m, err, episodes, seed)
}

/// [`final_ratio`] with the ẋ labels from `derivatives`.
fn final_ratio_with(
    method: Method,
    derivatives: Derivatives,
    n: usize,
    m: usize,
    err: f64,
    episodes: usize,
    seed: u64,
) -> f64 {
    let task = LqrTask::random(n, m, seed).unwrap();
    let optimum = RiccatiOptimum::solve(&task).unwrap().cost;
    let intervals = IntervalDistribution::new(IntervalKind::Uniform, 0.01, err).unwrap();
    let mut config = LearnerConfig::new(method, intervals);
    config.seed = seed;
    config.derivatives = derivatives;
    let mut learner = Learner::new(config, task.task_spec(0.01).unwrap()).unwrap();
    let mut env = Environment::new(task.clone());
    let mut last = f64::NAN;
    for _ in 0..episodes {
        last = learner.run_episode(&mut env, &task, EpisodeSeeds::all(seed)).unwrap().eval_cost / optimum;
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

#[test]
fn from_timestamped_states_alone_ct_is_still_unaffected_by_e() {
    // The same task without ẋ labels (`--derivatives none`): the model of ẋ is fitted by
    // matching its exact flow between observation times. CT stays within 1 % across e and of
    // CT with exact labels; finite differences, the naive fit, lose more at e = 2.
    let (n, m, episodes) = (24, 4, 15);
    let none: Vec<f64> = [1.0, 1.5, 2.0]
        .iter()
        .map(|&e| final_ratio_with(Method::Ct, Derivatives::StatesOnly, n, m, e, episodes, 0))
        .collect();
    let exact = final_ratio(Method::Ct, n, m, 2.0, episodes, 0);
    let fd = final_ratio_with(Method::Ct, Derivatives::Fd, n, m, 2.0, episodes, 0);
    eprintln!("CT from states at e = 1, 1.5, 2: {none:?}; at e = 2 exact labels {exact}, fd {fd}");
    for r in &none[1..] {
        assert!((r / none[0] - 1.0).abs() < 0.01, "CT from states moved with e: {none:?}");
    }
    assert!((none[2] / exact - 1.0).abs() < 0.01, "states alone {} vs exact labels {exact}", none[2]);
    assert!(fd - exact > 2.0 * (none[2] - exact).abs(), "fd {fd}, none {}, exact {exact}", none[2]);
}
