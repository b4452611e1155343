//! The viz node records a run to an .rrd the real Rerun CLI accepts, and nothing it does (or
//! suffers) changes the run.

use std::path::Path;
use std::process::Command;
use std::time::Duration;

use timeless_e2e::*;

/// The `rerun` CLI of rerun-sdk==0.36.3 (the README's test command puts it on PATH).
fn rerun() -> Command {
    let found =
        std::env::var_os("PATH").map(|p| std::env::split_paths(&p).any(|d| d.join("rerun").is_file())).unwrap_or(false);
    assert!(found, "the viz tests need the `rerun` CLI on PATH: pip install rerun-sdk==0.36.3 (see README)");
    Command::new("rerun")
}

/// `rerun rrd print --verbose` of an .rrd.
fn print(rrd: &Path) -> String {
    let out = rerun().args(["rrd", "print", "--verbose"]).arg(rrd).output().unwrap();
    assert!(out.status.success(), "rerun rrd print: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

#[test]
fn a_sim_time_run_with_viz_writes_an_rrd_that_rerun_verifies() {
    let (dir, ns) = scratch("viz-rrd");
    let file = write_launch(&dir, &small_stack("vizrrd", Clock::Sim).with_viz(true));
    let runs = dir.join("runs");
    let out = run_to_end(&file, &ns, &runs, &["--episodes", "3"]);
    assert!(out.contains("all 5 nodes alive"), "{out}");
    let rrd = runs.join("latest/run.rrd");
    assert!(rrd.exists(), "no run.rrd: {out}");
    let verify = rerun().args(["rrd", "verify"]).arg(&rrd).output().unwrap();
    assert!(verify.status.success(), "rerun rrd verify: {}", String::from_utf8_lossy(&verify.stderr));
    let text = print(&rrd);
    for path in [
        "/state/ep000/x0",
        "/control/ep000/u0",
        "/phase/ep000",
        "/timing/interval_histogram",
        "/cost/eval",
        "/log/events",
        "/model/prediction_error",
    ] {
        assert!(text.contains(path), "{path} missing from the recording:\n{}", &text[..text.len().min(4000)]);
    }
    // Sim time: the plant publishes one state per delivered sample and a final one at T.
    let samples: Vec<u64> = run_record(&runs).episodes.iter().map(|e| e.samples.expect("counted")).collect();
    assert_eq!(samples.len(), 3);
    for (episode, n) in samples.iter().enumerate() {
        for component in ["state/ep{e}/x0", "state/ep{e}/x3", "control/ep{e}/u1"] {
            let path = format!("/{}", component.replace("{e}", &format!("{episode:03}")));
            assert_eq!(scalar_rows(&text, &path), n + 1, "{path}: one row per published state");
        }
    }
}

#[test]
fn a_fleets_recording_has_one_entity_tree_per_robot_and_one_cost_curve() {
    let (dir, ns) = scratch("viz-fleet");
    let mut spec = small_stack("vizfleet", Clock::Sim).with_viz(true);
    spec.fleet = Some(2);
    let file = write_launch(&dir, &spec);
    let runs = dir.join("runs");
    run_to_end(&file, &ns, &runs, &["--episodes", "2"]);
    let text = print(&runs.join("latest/run.rrd"));
    let samples: Vec<u64> = results_samples(&runs);
    for robot in 0..2 {
        for path in ["state/ep000/x0", "control/ep001/u1", "timing/ep000/interval", "phase/ep001"] {
            let path = format!("/robot/{robot}/{path}");
            assert!(text.contains(&path), "{path} missing from the recording");
        }
    }
    assert!(!text.contains(" - /state/ep000/x0 - "), "a fleet robot's series is not at the top");
    // Every published state of both robots is in its own tree: their sum is the update's samples
    // plus one final state per robot.
    let rows = scalar_rows(&text, "/robot/0/state/ep000/x0") + scalar_rows(&text, "/robot/1/state/ep000/x0");
    assert_eq!(rows, samples[0] + 2, "robot 0's and robot 1's states of episode 0");
    assert!(text.contains("/cost/eval"), "the shared cost curve");
}

/// Per-episode `samples` of the newest run's results.json.
fn results_samples(runs: &Path) -> Vec<u64> {
    let text = std::fs::read_to_string(runs.join("latest/results.json")).unwrap();
    let json: serde_json::Value = serde_json::from_str(&text).unwrap();
    json["runs"][0]["episodes"].as_array().unwrap().iter().map(|e| e["samples"].as_u64().unwrap()).collect()
}

/// Rows of the scalar column of `path`, summed over its chunks in `rerun rrd print --verbose`.
fn scalar_rows(text: &str, path: &str) -> u64 {
    text.lines()
        .filter(|l| l.contains(&format!(" - {path} - ")) && l.contains("@Scalars:scalars"))
        .filter_map(|l| l.split(" with ").nth(1)?.split(' ').next()?.parse::<u64>().ok())
        .sum()
}

#[test]
fn viz_killed_and_fed_garbage_changes_nothing_in_the_run() {
    use zenoh::Wait;
    let (dir, ns) = scratch("viz-kill");
    let base = dir.join("base");
    let without = write_launch(&dir, &small_stack("viznone", Clock::Sim));
    run_to_end(&without, &format!("{ns}-base"), &base, &[]);
    let with = write_launch(&dir, &small_stack("vizkill", Clock::Sim).with_viz(true));
    let runs = dir.join("runs");
    let mut run = Launched::start(&with, &ns, &runs, &[]);
    let router = run.embedded_router();
    run.wait_for_episode(&ns, 2, Duration::from_secs(120));
    let session = router.probe_client();
    let keys = timeless_msgs::Keys::new(&ns).unwrap();
    for i in 0..2000u32 {
        let junk: Vec<u8> = (0..(i % 97)).map(|b| (b * 31 + i) as u8).collect();
        let _ = session.put(keys.plant_state().key(), junk.clone()).wait();
        let _ = session.put(keys.obs().key(), junk).wait();
    }
    signal(node_pid(&ns, "viz"), libc::SIGKILL);
    let status = run.finish(Duration::from_secs(240));
    let out = run.output();
    assert!(status.success(), "{out}");
    assert!(out.contains("[launch] viz died (None); restart 1/3"), "{out}");
    assert_eq!(curve(&runs), curve(&base), "viz changed the run");
    assert!(runs.join("latest/run.rrd").exists());
}

#[test]
fn timeless_exp_writes_its_learning_curves_as_an_rrd_with_the_stacks_cost_entities() {
    let (dir, _) = scratch("exp-rrd");
    let rrd = dir.join("curves.rrd");
    let status = Command::new(bin_dir().join("timeless-exp"))
        .args(["exp1", "--seeds", "1", "--episodes", "2", "--policy-steps", "3", "--methods", "ct", "--out"])
        .arg(dir.join("out"))
        .arg("--rrd")
        .arg(&rrd)
        .status()
        .unwrap();
    assert!(status.success());
    let verify = rerun().args(["rrd", "verify"]).arg(&rrd).output().unwrap();
    assert!(verify.status.success(), "rerun rrd verify: {}", String::from_utf8_lossy(&verify.stderr));
    let text = print(&rrd);
    for dt in ["0.01", "0.05", "0.1", "0.5"] {
        for name in ["eval", "optimum", "static_optimum"] {
            let path = format!("/cost/ct-n8-m8-dt{dt}-uniform-e1-s0/{name}");
            assert_eq!(scalar_rows(&text, &path), 2, "{path}: one row per episode");
        }
    }
}
