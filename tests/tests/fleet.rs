//! A fleet of robots feeds one learner: every robot (plant, perception, controller under
//! timeless/<ns>/robot/<i>/) runs each episode with the shared policy and its own random streams,
//! and one update learns from all of their samples. In sim time the stack's fleet and core's
//! in-process fleet (`Learner::run_fleet_episode` with `LearnerConfig::for_fleet`) give the same
//! eval curve, bit for bit: a robot whose data the learner dropped, duplicated, or drew from
//! another robot's streams would change it.

use timeless_core::learner::{Learner, LearnerConfig, Method};
use timeless_core::lqr::LqrTask;
use timeless_core::sim::environment::{Environment, EpisodeSeeds};
use timeless_core::sim::intervals::{IntervalDistribution, IntervalKind};
use timeless_e2e::*;

const EPISODES: usize = 5;
const ROBOTS: u64 = 3;

/// small_stack's task and seeds, learned in process by a fleet of `robots`: (eval, samples) per update.
fn in_process_fleet(robots: u64) -> Vec<(f64, u64)> {
    let task = LqrTask::random(4, 2, 3).unwrap();
    let intervals = IntervalDistribution::new(IntervalKind::Uniform, 0.01, 2.0).unwrap();
    let mut config = LearnerConfig::new(Method::Ct, intervals).for_fleet(robots);
    config.seed = 3;
    let mut learner = Learner::new(config, task.task_spec(0.01).unwrap()).unwrap();
    let mut env = Environment::new(task.clone());
    let seeds = EpisodeSeeds { plant: 3, perception: 1, controller: 2 };
    (0..EPISODES)
        .map(|_| {
            let out = learner.run_fleet_episode(&mut env, &task, seeds, robots).unwrap();
            (out.eval_cost, out.samples.expect("counted"))
        })
        .collect()
}

#[test]
fn a_sim_time_fleet_learns_what_the_in_process_fleet_learns_bit_for_bit() {
    let (dir, ns) = scratch("fleet");
    let mut spec = small_stack("fleet", Clock::Sim).set("learner", "episodes", EPISODES as i64).with_viz(true);
    spec.fleet = Some(ROBOTS);
    let file = write_launch(&dir, &spec);
    let runs = dir.join("runs");
    let out = run_to_end(&file, &ns, &runs, &[]);
    assert!(out.contains(&format!("all {} nodes alive", 3 * ROBOTS + 2)), "{out}");

    let expected = in_process_fleet(ROBOTS);
    let single = in_process_fleet(1);
    assert_ne!(expected[0].0, single[0].0, "the fleet's first update differs from a single robot's");
    assert_eq!(curve(&runs), expected.iter().map(|e| e.0).collect::<Vec<_>>(), "stack fleet vs in-process fleet");

    let run = run_record(&runs);
    assert_eq!(run.robots, Some(ROBOTS));
    let samples: Vec<u64> = run.episodes.iter().map(|e| e.samples.expect("counted")).collect();
    assert_eq!(samples, expected.iter().map(|e| e.1).collect::<Vec<_>>(), "every robot's samples, merged");
    assert!(samples.iter().zip(&single).all(|(s, one)| *s > 2 * one.1), "{samples:?}: about {ROBOTS}× one robot's");
    let walls: Vec<f64> = run.episodes.iter().map(|e| e.wall_seconds.expect("a stack run's")).collect();
    assert!(walls.windows(2).all(|w| w[1] > w[0]), "wall_seconds grows: {walls:?}");

    // Each robot's nodes logged on their own (that only robot 0's plant evaluates is launch's
    // unit test: the others get --skip-eval).
    for i in 0..ROBOTS {
        for node in timeless_msgs::ROBOT_NODES {
            let log = std::fs::read_to_string(runs.join(format!("latest/robot-{i}-{node}.log"))).unwrap();
            assert!(log.contains("shutting down"), "robot {i} {node}: {log}");
        }
    }
}

#[test]
fn a_fleet_launch_file_with_a_bad_fleet_exits_2_naming_it() {
    let (dir, ns) = scratch("fleet-bad");
    for (fleet, tasks, field) in [(0, "same", "fleet"), (2, "mixed", "fleet_tasks")] {
        let mut spec = small_stack("fleet-bad", Clock::Sim);
        spec.fleet = Some(fleet);
        spec.fleet_tasks = Some(tasks.into());
        let file = write_launch(&dir, &spec);
        let mut run = Launched::start(&file, &ns, &dir.join("runs"), &[]);
        let status = run.finish(std::time::Duration::from_secs(30));
        assert_eq!(status.code(), Some(2), "{}", run.output());
        assert!(run.output().contains(field), "{}", run.output());
    }
}
