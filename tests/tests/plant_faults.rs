//! A plant at fault is named as such, and nothing it started outlives it: a helper holding its
//! pipes does not hide its death, a spec no node can use stops the run at once naming the plant
//! and the field, and a plant in another language that opens its session from the handed
//! configuration alone comes up every time.

use std::path::Path;
use std::time::{Duration, Instant};

use timeless_e2e::*;

/// Whether process `pid` is gone (or a zombie nobody has reaped yet).
fn gone(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .map(|s| matches!(s.rsplit(')').next().and_then(|r| r.split_whitespace().next()), Some("Z" | "X")))
        .unwrap_or(true)
}

/// Waits up to `within` for `pid` to be gone (a SIGKILL takes effect when the kernel runs it).
fn gone_within(pid: u32, within: Duration) -> bool {
    let deadline = Instant::now() + within;
    while Instant::now() < deadline {
        if gone(pid) {
            return true;
        }
        std::thread::yield_now();
    }
    gone(pid)
}

fn read_pid(path: &Path) -> u32 {
    std::fs::read_to_string(path).expect("the helper's pid file").trim().parse().expect("a pid")
}

#[test]
fn a_plant_whose_helper_holds_its_pipes_is_restarted_and_the_helper_dies_with_it() {
    let (dir, ns) = scratch("pipes");
    let pidfile = dir.join("helper.pid");
    // The plant starts a helper that inherits its stdout and stderr and sleeps, then becomes the
    // real plant: when the plant dies its pipes stay open.
    let script = format!(
        "sleep 300 & echo $! > {}; exec {} \"$@\"",
        pidfile.display(),
        bin_dir().join("timeless-plant").display()
    );
    let spec = small_stack("pipes", Clock::Sim).set("learner", "episodes", 6).set(
        "plant",
        "command",
        vec!["sh", "-c", &script, "sh"],
    );
    let file = write_launch(&dir, &spec);
    let runs = dir.join("runs");
    let mut run = Launched::start(&file, &ns, &runs, &[]);
    run.wait_for_episode(&ns, 2, Duration::from_secs(120));
    let helper = read_pid(&pidfile);
    assert!(!gone(helper), "the helper runs");
    let killed = Instant::now();
    signal(node_pid(&ns, "plant"), libc::SIGKILL);
    run.wait_for("[launch] plant died (None); restart 1/3", Duration::from_secs(5));
    assert!(killed.elapsed() < Duration::from_secs(5));
    assert!(gone_within(helper, Duration::from_secs(2)), "the dead plant's helper survived it");
    let status = run.finish(Duration::from_secs(180));
    assert!(status.success(), "{}", run.output());
    assert_eq!(curve(&runs).len(), 6, "the run went on to its end");
    let second = read_pid(&pidfile);
    assert_ne!(second, helper, "the restarted plant started its own helper");
    assert!(gone_within(second, Duration::from_secs(2)), "the helper outlived the run");
    assert!(processes_with(&ns).is_empty(), "orphans: {:?}", processes_with(&ns));
}

/// A plant that opens its session from the handed `--zenoh-config` alone (no endpoint, mode
/// or link rule of its own) and answers `plant/spec` with its first argument's reply:
/// `wrong-size`, a spec of n = 3 whose Q is 2×2; `garbage`, bytes that are no PlantSpec at all.
const SPEC_PLANT: &str = r#"
import sys, time, cbor2, zenoh
args = dict(a[2:].split("=", 1) for a in sys.argv[1:] if a.startswith("--") and "=" in a)
s = zenoh.open(zenoh.Config.from_file(args["zenoh-config"]))
root = "timeless/%s" % args["ns"]
spec = {"header": {"schema": 3, "seq": 1, "sim_time": 0.0, "wall_time_ns": 0}, "n": 3, "m": 1,
        "horizon": 1.0, "q": [1.0, 0.0, 0.0, 1.0], "r": [1.0], "x_star": [0.0] * 3, "u_star": [0.0],
        "x0": {"Uniform": {"low": [-1.0] * 3, "high": [1.0] * 3}}, "dt": 0.01, "simulator": "bad",
        "mode": "SimTime", "state_names": ["a", "b", "c"], "control_names": ["u"], "u_max": None, "region": None}
reply = cbor2.dumps(spec) if sys.argv[1] == "wrong-size" else b"\xa1\x61n\x61x"
q = s.declare_queryable(root + "/plant/spec", lambda query: query.reply(query.key_expr, reply))
t = s.liveliness().declare_token(root + "/alive/plant")
time.sleep(60)
"#;

/// Launches a stack whose plant is [`SPEC_PLANT`] answering `reply`, every node on its default
/// restart policy (none of them is to blame); returns the run and its namespace.
fn with_spec_plant(reply: &str, args: &[&str]) -> (Launched, String) {
    let (dir, ns) = scratch(&format!("spec-{reply}"));
    let python = venv_bin("python");
    let command = vec![python.to_str().unwrap(), "-c", SPEC_PLANT, reply];
    let spec = LaunchSpec::new("badspec", Clock::Sim).with_viz(false).set("plant", "command", command);
    let file = write_launch(&dir, &spec);
    (Launched::start(&file, &ns, &dir.join("runs"), args), ns)
}

#[test]
fn a_malformed_spec_ends_the_run_within_10_s_naming_the_plant_and_the_field() {
    let (mut run, ns) = with_spec_plant("wrong-size", &[]);
    run.wait_for("[launch] run folder", Duration::from_secs(60));
    let started = Instant::now();
    let status = run.finish(Duration::from_secs(10));
    let out = run.output();
    assert!(started.elapsed() < Duration::from_secs(10));
    assert_eq!(status.code(), Some(3), "{out}");
    assert!(
        out.contains("the plant `plant` answers plant/spec with an invalid spec")
            && out.contains("`q` has 4 entries, expected 9"),
        "{out}"
    );
    assert!(!out.contains("restart 1/3"), "a node was restarted for the plant's fault: {out}");
    assert!(processes_with(&ns).is_empty(), "orphans: {:?}", processes_with(&ns));
}

#[test]
fn a_spec_that_is_not_cbor_of_a_spec_is_the_plants_fault_too() {
    let (mut run, ns) = with_spec_plant("garbage", &["--links", "peer"]);
    let status = run.finish(Duration::from_secs(60));
    let out = run.output();
    assert_eq!(status.code(), Some(3), "{out}");
    assert!(out.contains("the plant `plant` answers plant/spec with an invalid spec (malformed message"), "{out}");
    assert!(processes_with(&ns).is_empty(), "orphans: {:?}", processes_with(&ns));
}

/// The SDK's plants add nothing to a handed configuration (nodes/plant-sdk/…/flags.py): what
/// makes them link as the Rust nodes do (the link rule) must be in the file the launcher writes.
#[test]
fn ten_launches_of_the_python_plant_in_peer_mode_all_start() {
    let plant = venv_bin("timeless-plant-mujoco");
    for i in 0..10 {
        let (dir, ns) = scratch(&format!("peerstart{i}"));
        let spec = LaunchSpec::new("peerstart", Clock::Sim)
            .with_viz(false)
            .set("plant", "command", plant.to_str().unwrap())
            .set("learner", "episodes", 1);
        let file = write_launch(&dir, &spec);
        let mut run = Launched::start(&file, &ns, &dir.join("runs"), &["--links", "peer"]);
        run.wait_for("[launch] all 4 nodes alive", Duration::from_secs(60));
        // Up is all this asks: the learner's first episode needs every link.
        run.wait_for_episode(&ns, 0, Duration::from_secs(60));
        signal(run.child.id(), libc::SIGTERM);
        let status = run.finish(Duration::from_secs(20));
        let out = run.output();
        assert!(status.code() == Some(130) || status.success(), "launch {i}: {out}");
        assert!(!out.contains("OpenSyn"), "launch {i} had a refused link: {out}");
        assert!(processes_with(&ns).is_empty(), "launch {i} left orphans: {:?}", processes_with(&ns));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
