//! Plants from outside, on the Python plant SDK (nodes/plant-sdk): the 60-line pendulum of its
//! example, and Gymnasium's Pendulum-v1 and InvertedPendulum-v5 through its adapter, each from
//! its own launch file (launch/*.toml, differing from lqr.toml only in [plant]), learn over the
//! real stack to within 1.2 of their reference; each keeps the contract (timeless-plant-check).

use std::path::Path;
use std::process::Command;
use std::time::Duration;

use timeless_e2e::*;

/// One test of this file at a time: the checker's wall-clock duty measures the plant's state
/// rate, and the launch files run the control path at SCHED_FIFO (rt_priority = 10, and these
/// tests run as root), which would preempt a plant being checked beside them.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

fn workspace() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
}

/// Runs the launch file `launch/<name>.toml` from the workspace root as a user would (sim
/// time, no viewer, `episodes` episodes); returns the run's record.
fn learn_from_launch_file(name: &str, episodes: u32) -> timeless_record::RunResult {
    let (dir, ns) = scratch(name);
    let runs = dir.join("runs");
    let mut command = Command::new(bin_dir().join("timeless-launch"));
    command.current_dir(workspace()).arg(format!("launch/{name}.toml"));
    command
        .args(["--clock", "sim", "--no-viz", "--episodes", &episodes.to_string(), "--ns", &ns, "--runs-dir"])
        .arg(&runs);
    let mut run = Launched::spawn(command);
    let status = run.finish(Duration::from_secs(300));
    assert!(status.success(), "{}", run.output());
    assert!(processes_with(&ns).is_empty(), "orphans: {:?}", processes_with(&ns));
    run_record(&runs)
}

fn assert_learns(run: &timeless_record::RunResult, simulator: &str, episodes: usize) {
    assert_eq!(run.setup.simulator, simulator);
    assert_eq!(run.episodes.len(), episodes);
    let ratios = run.ratios();
    assert!(ratios[episodes - 1] <= 1.2, "{simulator}: eval / reference per episode {ratios:?}");
    assert!(ratios[episodes - 1] < ratios[0] || ratios[0] <= 1.2, "{simulator} did not improve: {ratios:?}");
}

fn check(plant: &[&str]) {
    let (ok, report) = plant_check(plant);
    assert!(ok, "{plant:?} fails the contract:\n{report}");
}

#[test]
fn the_sdk_examples_pendulum_is_60_lines_keeps_the_contract_and_learns() {
    let _one = serial();
    let source = workspace().join("nodes/plant-sdk/src/timeless_plant/examples/pendulum.py");
    let lines = std::fs::read_to_string(&source).expect("the example").lines().count();
    assert!(lines <= 60, "{} has {lines} lines", source.display());
    check(&[venv_bin("timeless-plant-pendulum").to_str().unwrap()]);
    assert_learns(&learn_from_launch_file("python-pendulum", 8), "python-pendulum", 8);
}

#[test]
fn gymnasiums_pendulum_keeps_the_contract_and_learns_from_its_launch_file() {
    let _one = serial();
    let gym = venv_bin("timeless-plant-gym");
    check(&[gym.to_str().unwrap(), "--env", "Pendulum-v1", "--x0-low=-0.3,-0.3", "--x0-high=0.3,0.3"]);
    assert_learns(&learn_from_launch_file("gym-pendulum", 8), "gym:Pendulum-v1", 8);
}

#[test]
fn gymnasiums_inverted_pendulum_keeps_the_contract_and_learns_from_its_launch_file() {
    let _one = serial();
    let gym = venv_bin("timeless-plant-gym");
    check(&[gym.to_str().unwrap(), "--env", "InvertedPendulum-v5"]);
    assert_learns(&learn_from_launch_file("gym-inverted-pendulum", 8), "gym:InvertedPendulum-v5", 8);
}

#[test]
fn a_gym_environment_that_cannot_be_stepped_per_interval_is_refused_naming_the_flag() {
    let out = Command::new(venv_bin("timeless-plant-gym"))
        .args(["--env", "CartPole-v1"])
        .output()
        .expect("running the adapter");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("--env CartPole-v1"), "{err}");
}

#[test]
fn with_the_reward_as_its_cost_pendulum_is_scored_by_gymnasium_and_still_learns() {
    let _one = serial();
    let (dir, ns) = scratch("gym-reward");
    let gym = venv_bin("timeless-plant-gym");
    let spec = LaunchSpec::new("gym-reward", Clock::Sim)
        .with_viz(false)
        .set("plant", "command", vec![gym.to_str().unwrap(), "--env", "Pendulum-v1", "--cost=reward"])
        .set("plant", "x0_low", vec![-0.3, -0.3])
        .set("plant", "x0_high", vec![0.3, 0.3])
        .set("plant", "q", vec![10.0, 1.0])
        .set("plant", "region", vec![1.0, 8.0])
        .set("learner", "episodes", 8);
    let file = write_launch(&dir, &spec);
    run_to_end(&file, &ns, &dir.join("runs"), &[]);
    let run = run_record(&dir.join("runs"));
    // Pendulum-v1's reward is −(θ² + 0.1 θ̇² + 0.001 u²) per 50 ms step, weights that are not
    // the file's (Q = diag(10, 1), R = 0.1): the reference differs from the quadratic one
    // (0.2208 with these starts, measured by the gym-pendulum test's run).
    let reference = run.references.reference_cost.expect("a reference");
    assert!((reference - 0.2208).abs() > 0.01, "scored by the quadratic, not the reward: {reference}");
    assert_learns(&run, "gym:Pendulum-v1", 8);
}
