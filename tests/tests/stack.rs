//! The real processes, end to end, on a free loopback port and a unique namespace.

use std::time::{Duration, Instant};

use timeless_e2e::*;
use timeless_msgs::Keys;
use zenoh::Wait;

#[test]
fn sim_time_ct_learns_and_sees_the_configured_intervals() {
    let (dir, ns) = scratch("learn");
    let file = write_launch(&dir, &small_stack("learn", Clock::Sim));
    run_to_end(&file, &ns, &dir.join("runs"), &[]);
    let run = run_record(&dir.join("runs"));
    assert_eq!(run.episodes.len(), 15);
    let best = run.ratios().into_iter().fold(f64::INFINITY, f64::min);
    assert!(best <= 1.2, "eval/optimum per episode: {:?}", run.ratios());
    let (lo, hi) = interval_range(&run);
    // U[dt/2, 2dt]: max/min → e² = 4.
    assert!(lo >= 0.005 - 1e-9 && hi <= 0.02 + 1e-9, "{lo} {hi}");
    assert!(hi / lo > 3.5, "intervals span only {lo}..{hi}");
    // Every update says where its time went, and its policy phase counts the steps it took.
    for e in &run.episodes {
        let phases = e.phases.unwrap_or_else(|| panic!("episode {} has no phases", e.episode));
        let steps = e.policy_steps.map_or(0, |t| t.steps as u64);
        assert_eq!(phases.policy_steps, steps, "episode {}", e.episode);
        assert!(phases.policy > 0.0 && phases.fit + phases.policy + phases.selection <= e.train_seconds + 1e-9);
    }
    assert!(dir.join("runs/latest/results.json").exists());
    // Each node's shell counts the time its events took (heartbeat and exit line: `work_us`).
    for node in ["plant", "perception", "controller", "learner"] {
        let log = std::fs::read_to_string(dir.join(format!("runs/latest/{node}.log"))).unwrap();
        let exit = log.lines().rev().find(|l| l.contains("shutting down")).expect("an exit line");
        let work: u64 =
            exit.split("work_us=").nth(1).and_then(|v| v.split_whitespace().next()).unwrap().parse().unwrap();
        assert!(work > 0, "{node}: {exit}");
    }
    assert!(processes_with(&ns).is_empty(), "orphans: {:?}", processes_with(&ns));
}

#[test]
fn same_seed_in_sim_time_gives_the_same_eval_curve_over_router_or_peer_links() {
    let (dir, ns) = scratch("determinism");
    let file = write_launch(&dir, &small_stack("det", Clock::Sim));
    let mut curves = Vec::new();
    for (i, links) in ["peer", "peer", "router"].iter().enumerate() {
        let runs = dir.join(format!("runs{i}"));
        run_to_end(&file, &format!("{ns}-{i}"), &runs, &["--episodes", "6", "--links", links]);
        curves.push(curve(&runs));
    }
    assert_eq!(curves[0].len(), 6);
    assert_eq!(curves[0], curves[1], "record A != record B");
    assert_eq!(curves[0], curves[2], "peer links and the router give different records");
}

#[test]
fn a_wall_clock_run_completes_and_learns() {
    let (dir, ns) = scratch("wall");
    let file = write_launch(&dir, &small_stack("wall", Clock::Wall));
    run_to_end(&file, &ns, &dir.join("runs"), &["--episodes", "4"]);
    let run = run_record(&dir.join("runs"));
    let ratios = run.ratios();
    assert_eq!(ratios.len(), 4);
    assert!(ratios[3] < 1.5, "{ratios:?}");
    assert!(ratios[3] < ratios[0] || ratios[0] < 1.05, "no learning: {ratios:?}");
}

fn stops_within_two_seconds(signal_number: i32, test: &str) {
    let (dir, ns) = scratch(test);
    let file = write_launch(&dir, &small_stack(test, Clock::Wall));
    let mut run = Launched::start(&file, &ns, &dir.join("runs"), &["--episodes", "100"]);
    run.wait_for("all 4 nodes alive", Duration::from_secs(120));
    let nodes = |ns: &str| processes_with(ns).into_iter().filter(|(_, c)| !c.contains("timeless-launch")).count();
    assert_eq!(nodes(&ns), 4, "{:?}", processes_with(&ns));
    let start = Instant::now();
    signal(run.child.id(), signal_number);
    let status = run.finish(Duration::from_secs(10));
    let took = start.elapsed();
    assert!(!status.success());
    assert!(took < Duration::from_secs(2), "took {took:?}");
    assert!(processes_with(&ns).is_empty(), "orphans: {:?}", processes_with(&ns));
}

#[test]
fn sigint_stops_everything_within_two_seconds() {
    stops_within_two_seconds(libc::SIGINT, "sigint");
}

#[test]
fn sigterm_stops_everything_within_two_seconds() {
    stops_within_two_seconds(libc::SIGTERM, "sigterm");
}

#[test]
fn a_node_that_must_never_restart_makes_the_launcher_exit_non_zero_naming_it() {
    let (dir, ns) = scratch("kill");
    let file = write_launch(&dir, &small_stack("kill", Clock::Wall).set("plant", "restart", "never"));
    let mut run = Launched::start(&file, &ns, &dir.join("runs"), &["--episodes", "100"]);
    run.wait_for("all 4 nodes alive", Duration::from_secs(120));
    signal(node_pid(&ns, "plant"), libc::SIGKILL);
    let status = run.finish(Duration::from_secs(20));
    assert!(!status.success());
    assert!(run.output().contains("node `plant` died"), "{}", run.output());
    assert!(processes_with(&ns).is_empty(), "orphans: {:?}", processes_with(&ns));
}

#[test]
fn bad_values_exit_2_naming_the_field() {
    let (dir, ns) = scratch("bad");
    let cases: [(LaunchSpec, &str); 10] = [
        (small_stack("bad0", Clock::Sim).set("plant", "n", 0), "`n`"),
        (small_stack("bad1", Clock::Sim).set("perception", "err", 0.5), "`err`"),
        (small_stack("bad2", Clock::Sim).set("perception", "intervals", "gaussian"), "--intervals"),
        (small_stack("bad3", Clock::Sim).set("learner", "method", "pg"), "--method"),
        (small_stack("bad4", Clock::Sim).set("controller", "watchdog", -1.0), "`watchdog`"),
        (small_stack("bad5", Clock::Sim).set("perception", "drop", 1.5), "`drop`"),
        (small_stack("bad6", Clock::Sim).dt(-0.01), "`dt`"),
        (small_stack("bad7", Clock::Sim).set("perception", "latency_dist", "gauss:1"), "`latency-dist`"),
        (small_stack("bad8", Clock::Sim).set("perception", "latency_dist", "empirical:/no/such.csv"), "`latency-dist`"),
        (small_stack("bad9", Clock::Sim).set("perception", "capture_rate", 100.0), "`capture-rate`"),
    ];
    for (i, (spec, field)) in cases.iter().enumerate() {
        let file = write_launch(&dir, spec);
        let mut run = Launched::start(&file, &format!("{ns}-{i}"), &dir.join("runs"), &[]);
        let status = run.finish(Duration::from_secs(60));
        assert_eq!(status.code(), Some(2), "{field}: {}", run.output());
        assert!(run.output().contains(field), "should name {field}: {}", run.output());
    }
    let mut run = Launched::start(&dir.join("missing.toml"), &ns, &dir.join("runs"), &[]);
    assert_eq!(run.finish(Duration::from_secs(30)).code(), Some(2));
    assert!(run.output().contains("launch file"), "{}", run.output());
    let file = write_launch(&dir, &small_stack("bad-only", Clock::Sim));
    let mut run = Launched::start(&file, &format!("{ns}-only"), &dir.join("runs"), &["--only", "plant,planner"]);
    assert_eq!(run.finish(Duration::from_secs(30)).code(), Some(2));
    assert!(run.output().contains("`only`") && run.output().contains("planner"), "{}", run.output());
    // Authentication against an external router needs the credentials it was started with.
    let mut run = Launched::start(&file, &format!("{ns}-auth"), &dir.join("runs"), &["--connect", "tcp/127.0.0.1:1"]);
    assert_eq!(run.finish(Duration::from_secs(30)).code(), Some(2));
    assert!(run.output().contains("`auth`") && run.output().contains("secrets"), "{}", run.output());
    assert!(processes_with(&ns).is_empty());
}

#[test]
fn the_controller_watchdog_sends_the_safe_command_when_observations_stop() {
    let (dir, ns) = scratch("watchdog");
    let file = write_launch(&dir, &small_stack("watchdog", Clock::Wall));
    let mut run = Launched::start(&file, &ns, &dir.join("runs"), &["--episodes", "100"]);
    run.wait_for_episode(&ns, 0, Duration::from_secs(120));
    let session = run.embedded_router().probe_client();
    let commands = session.declare_subscriber(Keys::new(&ns).unwrap().cmd().key()).wait().unwrap();
    // Freeze perception: observations stop, but no process dies (the launcher restarts it soon).
    let pid = node_pid(&ns, "perception");
    signal(pid, libc::SIGSTOP);
    let deadline = Instant::now() + Duration::from_secs(10);
    let safe = loop {
        let left = deadline.saturating_duration_since(Instant::now());
        let Ok(Some(sample)) = commands.recv_timeout(left) else { break None };
        // The watchdog's command answers no observation.
        match timeless_msgs::decode::<timeless_msgs::Command>(&sample.payload().to_bytes()) {
            Ok(cmd) if cmd.obs_seq.is_none() => break Some(cmd),
            _ => {}
        }
    };
    signal(pid, libc::SIGCONT);
    let safe = safe.unwrap_or_else(|| panic!("no watchdog command within 10 s:\n{}", run.output()));
    assert!(safe.u.iter().all(|u| *u == 0.0), "the safe command is the plant's u* = 0: {safe:?}");
    signal(run.child.id(), libc::SIGINT);
    run.finish(Duration::from_secs(10));
    assert!(processes_with(&ns).is_empty(), "orphans: {:?}", processes_with(&ns));
}

#[test]
fn connect_uses_an_external_router_instead_of_the_embedded_one() {
    let (dir, ns) = scratch("connect");
    let port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let _router = zenoh::open(timeless_node::SessionConfig::router(&endpoint).build().unwrap()).wait().unwrap();
    let file = write_launch(&dir, &small_stack("connect", Clock::Sim));
    let out = run_to_end(&file, &ns, &dir.join("runs"), &["--episodes", "2", "--connect", &endpoint, "--no-auth"]);
    assert!(!out.contains("embedded zenoh router"), "{out}");
    assert_eq!(curve(&dir.join("runs")).len(), 2, "the episodes ran through the external router");
}

/// A perception process on a router this test hosts, whose plant/spec never answers; returns
/// once the node has asked for it (its session is up), with the router and the silent queryable.
fn perception_waiting_for_its_plant(
    ns: &str,
    env: &[(&str, &str)],
) -> (zenoh::Session, zenoh::query::Queryable<()>, std::process::Child) {
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let router = zenoh::open(timeless_node::SessionConfig::router(&endpoint).build().unwrap()).wait().unwrap();
    let (asked_tx, asked) = std::sync::mpsc::channel();
    let keys = timeless_msgs::Keys::new(ns).unwrap();
    let silent_plant = router
        .declare_queryable(keys.spec().key())
        .callback(move |_query| {
            let _ = asked_tx.send(());
        })
        .wait()
        .unwrap();
    let child = std::process::Command::new(bin_dir().join("timeless-perception"))
        .args(["--ns", ns, "--connect", &endpoint])
        .envs(env.iter().copied())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    asked.recv_timeout(Duration::from_secs(30)).expect("the node never asked for plant/spec");
    (router, silent_plant, child)
}

#[test]
fn a_node_stuck_waiting_for_its_plant_stops_within_two_seconds_of_sigterm() {
    let (_dir, ns) = scratch("stuck-term");
    let (_router, _plant, mut child) = perception_waiting_for_its_plant(&ns, &[]);
    assert!(child.try_wait().unwrap().is_none(), "it should still be waiting for the plant");
    let start = Instant::now();
    signal(child.id(), libc::SIGTERM);
    loop {
        if child.try_wait().unwrap().is_some() {
            break;
        }
        assert!(start.elapsed() < Duration::from_secs(2), "still running 2 s after SIGTERM");
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// The names of a process's threads.
fn thread_names(pid: u32) -> Vec<String> {
    let tasks = std::fs::read_dir(format!("/proc/{pid}/task")).expect("the process's threads");
    tasks
        .flatten()
        .filter_map(|t| std::fs::read_to_string(t.path().join("comm")).ok())
        .map(|n| n.trim().to_string())
        .collect()
}

#[test]
fn a_node_runs_on_the_stacks_zenoh_runtime_unless_the_user_sets_one() {
    let (_dir, ns) = scratch("runtime");
    // Zenoh's `net` runtime opens the node's link to the router: its own thread unless it is
    // handed over to `rx`, as the stack's runtime does. (Counting `rx` threads is not stable:
    // one CI run saw one `rx` name of three workers, the rest still under the process's name.)
    let reactor = |names: &[String]| names.iter().any(|n| n.starts_with("net-") || n.starts_with("acc-"));
    let (_router, _plant, mut child) = perception_waiting_for_its_plant(&ns, &[]);
    let names = thread_names(child.id());
    let _ = child.kill();
    let _ = child.wait();
    assert!(names.iter().any(|n| n.starts_with("rx-")), "an rx worker: {names:?}");
    assert!(!reactor(&names), "the reactors handed to rx: {names:?}");
    let (_router, _plant, mut child) =
        perception_waiting_for_its_plant(&ns, &[("ZENOH_RUNTIME", "(rx: (worker_threads: 3))")]);
    let names = thread_names(child.id());
    let _ = child.kill();
    let _ = child.wait();
    assert!(reactor(&names), "the user's ZENOH_RUNTIME wins (no handover): {names:?}");
}

#[test]
fn a_learner_busy_training_stops_within_two_seconds_of_sigterm() {
    let (dir, ns) = scratch("busy-term");
    let spec = small_stack("busyterm", Clock::Sim).set("plant", "n", 64).set("plant", "m", 8).set(
        "learner",
        "policy_steps",
        5000,
    );
    let file = write_launch(&dir, &spec);
    let mut run = Launched::start(&file, &ns, &dir.join("runs"), &[]);
    let router = run.embedded_router();
    run.wait_for("all 4 nodes alive", Duration::from_secs(120));
    // Its heartbeat says when it is deep inside one event: training the first episode.
    let session = router.probe_client();
    let keys = timeless_msgs::Keys::new(&ns).unwrap();
    let beats = session.declare_subscriber(keys.heartbeat("learner").key()).wait().unwrap();
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        let sample = beats.recv_timeout(Duration::from_secs(5)).unwrap().expect("a heartbeat");
        let beat: timeless_msgs::Heartbeat = timeless_msgs::decode(&sample.payload().to_bytes()).unwrap();
        if beat.busy_ms >= 300 {
            break;
        }
        assert!(Instant::now() < deadline, "the learner never got busy");
    }
    let pid = node_pid(&ns, "learner");
    let start = Instant::now();
    signal(pid, libc::SIGTERM);
    while std::path::Path::new(&format!("/proc/{pid}")).exists()
        && !std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default().contains(") Z")
    {
        assert!(start.elapsed() < Duration::from_secs(2), "the busy learner still runs 2 s after SIGTERM");
        std::thread::sleep(Duration::from_millis(10));
    }
    eprintln!("busy learner stopped {:?} after SIGTERM", start.elapsed());

    signal(run.child.id(), libc::SIGINT);
    run.finish(Duration::from_secs(10));
    let log = std::fs::read_to_string(dir.join("runs/latest/learner.log")).unwrap();
    assert!(log.contains("did not stop within 1.5 s of the signal"), "the shell's own exit stopped it: {log}");
    assert!(processes_with(&ns).is_empty(), "orphans: {:?}", processes_with(&ns));
}

#[test]
fn a_perception_pipeline_slower_than_the_control_period_runs_deterministically_in_sim_time() {
    let (dir, ns) = scratch("pipeline");
    // Frames at 100 Hz taking U[0, 40] ms: up to four in flight, the overtaken ones dropped.
    let spec = small_stack("pipeline", Clock::Sim)
        .set("perception", "err", 1.0)
        .set("perception", "latency_dist", "uniform:0.0,0.04")
        .set("perception", "delivery", "freshest")
        .set("learner", "episodes", 6);
    let file = write_launch(&dir, &spec);
    let mut curves = Vec::new();
    for _ in 0..2 {
        run_to_end(&file, &ns, &dir.join("runs"), &[]);
        curves.push(curve(&dir.join("runs")));
    }
    assert_eq!(curves[0].len(), 6);
    assert_eq!(curves[0], curves[1], "the same seed gives the same curve");
    assert!(curves[0][5] < curves[0][0], "{:?}", curves[0]);
    let log = std::fs::read_to_string(dir.join("runs/latest/perception.log")).unwrap();
    assert!(log.contains("freshest delivery dropped frames"), "{log}");
    // The plant scores each policy through the pipeline too; results.json records it.
    let run = run_record(&dir.join("runs"));
    assert_eq!(run.latency_dist.as_deref(), Some("uniform:0,0.04"));
    assert_eq!(run.compensate.as_deref(), Some("none"), "the controller's spec is recorded");
    let last = &run.episodes[5];
    let score = last.latency.expect("the plant scored the policy through the pipeline");
    let (stale, continuous) = (score.cost, last.eval_cost);
    assert!(stale > 0.0 && score.std_error > 0.0, "{last:?}");
    assert!(score.compensated.is_some(), "CT's policy carries its model: {last:?}");
    assert!((stale / continuous - 1.0).abs() < 1.0, "{stale} vs {continuous}");
    // The controller compensating with the learner's model acts on other states: other data.
    let compensated = write_launch(&dir, &spec.clone().set("controller", "compensate", "model"));
    run_to_end(&compensated, &ns, &dir.join("runs"), &[]);
    let with_model = curve(&dir.join("runs"));
    assert_eq!(with_model.len(), 6);
    assert_ne!(with_model[1..], curves[0][1..], "compensation changed nothing");
    assert!(with_model[5] < with_model[0], "{with_model:?}");
    assert_eq!(run_record(&dir.join("runs")).compensate.as_deref(), Some("model"));
}
