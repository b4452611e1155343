//! Restarts change nothing: a kill -9 of any node mid-run, or a node that stops making
//! progress, ends with the same eval curve, bit for bit, as the uninterrupted run (sim time).

use std::time::{Duration, Instant};

use timeless_e2e::*;

const EPISODES: i64 = 15;

fn spec(name: &str) -> LaunchSpec {
    small_stack(name, Clock::Sim).set("learner", "episodes", EPISODES)
}

/// The episode in 2..=9 after which `node` is killed, from the test's seed: each node's kill
/// lands at another point, the same in every run (set TIMELESS_KILL_SEED to try others).
fn kill_episode(node: &str) -> u64 {
    let seed: u64 = std::env::var("TIMELESS_KILL_SEED").ok().and_then(|s| s.parse().ok()).unwrap_or(0);
    let hash = node.bytes().fold(seed, |h, b| h.wrapping_mul(31).wrapping_add(b as u64));
    2 + hash % 8
}

/// Transitions the buffer must hold: a CT learner keeps every observation of every episode.
fn expected_buffer(runs: &std::path::Path) -> u64 {
    run_record(runs).episodes.iter().map(|e| e.samples.expect("counted")).sum()
}

fn kill_9_mid_run_changes_nothing(node: &str) {
    let (dir, ns) = scratch(&format!("kill9-{node}"));
    let file = write_launch(&dir, &spec(&format!("kill9-{node}")));
    let base = dir.join("base");
    run_to_end(&file, &format!("{ns}-base"), &base, &[]);
    let runs = dir.join("runs");
    let mut run = Launched::start(&file, &ns, &runs, &[]);
    let k = kill_episode(node);
    eprintln!("killing {node} after episode {k}");
    run.wait_for_episode(&ns, k, Duration::from_secs(120));
    signal(node_pid(&ns, node), libc::SIGKILL);
    let status = run.finish(Duration::from_secs(240));
    let out = run.output();
    assert!(status.success(), "{out}");
    assert!(out.contains(&format!("[launch] {node} died (None); restart 1/3")), "{out}");
    if node != "learner" {
        assert!(!out.contains("[launch] learner died"), "the learner never has to die: {out}");
    } else {
        assert!(out.contains("resumed from checkpoint"), "{out}");
    }
    assert_eq!(curve(&runs).len(), EPISODES as usize);
    assert_eq!(curve(&runs), curve(&base), "killed {node} after episode {k}: the curve changed");
    let state = checkpoint_state(&runs);
    assert_eq!(state["episodes"], EPISODES);
    assert_eq!(state["buffer_len"].as_u64().unwrap(), expected_buffer(&runs), "an accepted sample was lost");
    assert_eq!(checkpoint_state(&base)["buffer_len"], state["buffer_len"]);
    assert!(processes_with(&ns).is_empty(), "orphans: {:?}", processes_with(&ns));
}

#[test]
fn kill_9_of_the_learner_mid_run_changes_nothing() {
    kill_9_mid_run_changes_nothing("learner");
}

#[test]
fn kill_9_of_the_plant_mid_run_changes_nothing() {
    kill_9_mid_run_changes_nothing("plant");
}

#[test]
fn kill_9_of_perception_mid_run_changes_nothing() {
    kill_9_mid_run_changes_nothing("perception");
}

#[test]
fn kill_9_of_the_controller_mid_run_changes_nothing() {
    kill_9_mid_run_changes_nothing("controller");
}

#[test]
fn a_node_that_is_alive_but_stuck_is_restarted_and_the_run_is_unchanged() {
    let (dir, ns) = scratch("stuck");
    let file = write_launch(&dir, &spec("stuck"));
    let base = dir.join("base");
    run_to_end(&file, &format!("{ns}-base"), &base, &[]);
    let runs = dir.join("runs");
    let mut run = Launched::start(&file, &ns, &runs, &[]);
    run.wait_for_episode(&ns, 3, Duration::from_secs(120));
    // Frozen, not dead: its liveliness token stays up, only its heartbeat stops.
    let pid = node_pid(&ns, "controller");
    signal(pid, libc::SIGSTOP);
    let stopped = Instant::now();
    let line = run.wait_for("controller is stuck", Duration::from_secs(10));
    let detected = stopped.elapsed();
    assert!(line.contains("no heartbeat"), "{line}");
    eprintln!("stuck controller detected after {detected:?}");
    assert!(detected < Duration::from_secs(3), "detected after {detected:?}");
    let status = run.finish(Duration::from_secs(240));
    let out = run.output();
    assert!(status.success(), "{out}");
    assert!(out.contains("[launch] controller died (None); restart 1/3"), "{out}");
    assert_eq!(curve(&runs), curve(&base), "the curve changed");
    assert!(attempts(&runs).iter().any(|&a| a > 1), "the episode in flight was retried: {:?}", attempts(&runs));
}
