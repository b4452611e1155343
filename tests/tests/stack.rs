//! The real processes, end to end, on a free loopback port and a unique namespace.

use std::time::{Duration, Instant};

use timeless_e2e::*;

#[test]
fn sim_time_ct_learns_and_sees_the_configured_intervals() {
    let (dir, ns) = scratch("learn");
    let file = launch_file(&dir, "learn", "sim", "");
    let mut run = Launched::start(&file, &ns, &dir.join("runs"), &[]);
    let status = run.finish(Duration::from_secs(240));
    assert!(status.success(), "{}", run.output());
    let rows = eval_rows(&dir.join("runs"));
    assert_eq!(rows.len(), 15);
    let best = rows.iter().map(|r| r.1).fold(f64::INFINITY, f64::min);
    assert!(best <= 1.2, "eval/optimum per episode: {:?}", rows.iter().map(|r| r.1).collect::<Vec<_>>());
    let lo = rows.iter().map(|r| r.2).fold(f64::INFINITY, f64::min);
    let hi = rows.iter().map(|r| r.3).fold(0.0, f64::max);
    // U[dt/2, 2dt]: max/min → e² = 4.
    assert!(lo >= 0.005 - 1e-9 && hi <= 0.02 + 1e-9, "{lo} {hi}");
    assert!(hi / lo > 3.5, "intervals span only {lo}..{hi}");
    assert!(dir.join("runs/latest/results.json").exists());
    assert!(processes_with(&ns).is_empty(), "orphans: {:?}", processes_with(&ns));
}

#[test]
fn same_seed_in_sim_time_gives_the_same_eval_curve() {
    let (dir, ns) = scratch("determinism");
    let file = launch_file(&dir, "det", "sim", "");
    let mut curves = Vec::new();
    for i in 0..2 {
        let runs = dir.join(format!("runs{i}"));
        let mut run = Launched::start(&file, &format!("{ns}-{i}"), &runs, &["--episodes", "6"]);
        assert!(run.finish(Duration::from_secs(240)).success(), "{}", run.output());
        curves.push(eval_rows(&runs).iter().map(|r| r.0).collect::<Vec<_>>());
    }
    assert_eq!(curves[0].len(), 6);
    assert_eq!(curves[0], curves[1], "record A != record B");
}

#[test]
fn a_wall_clock_run_completes_and_learns() {
    let (dir, ns) = scratch("wall");
    let file = launch_file(&dir, "wall", "wall", "");
    let mut run = Launched::start(&file, &ns, &dir.join("runs"), &["--episodes", "4"]);
    assert!(run.finish(Duration::from_secs(240)).success(), "{}", run.output());
    let rows = eval_rows(&dir.join("runs"));
    assert_eq!(rows.len(), 4);
    assert!(rows[3].1 < 1.5, "{rows:?}");
    assert!(rows[3].0 < rows[0].0 || rows[0].1 < 1.05, "no learning: {rows:?}");
}

#[test]
fn sigint_stops_everything_within_two_seconds() {
    let (dir, ns) = scratch("sigint");
    let file = launch_file(&dir, "sigint", "wall", "");
    let mut run = Launched::start(&file, &ns, &dir.join("runs"), &["--episodes", "100"]);
    run.wait_for("all 4 nodes alive", Duration::from_secs(120));
    let nodes = |ns: &str| processes_with(ns).into_iter().filter(|(_, c)| !c.contains("timeless-launch")).count();
    assert_eq!(nodes(&ns), 4, "{:?}", processes_with(&ns));
    let start = Instant::now();
    signal(run.child.id(), libc::SIGINT);
    let status = run.finish(Duration::from_secs(10));
    let took = start.elapsed();
    assert!(!status.success());
    assert!(took < Duration::from_secs(2), "took {took:?}");
    assert!(processes_with(&ns).is_empty(), "orphans: {:?}", processes_with(&ns));
}

#[test]
fn kill_9_of_a_node_makes_the_launcher_exit_non_zero_naming_it() {
    let (dir, ns) = scratch("kill");
    let file = launch_file(&dir, "kill", "wall", "");
    let mut run = Launched::start(&file, &ns, &dir.join("runs"), &["--episodes", "100"]);
    run.wait_for("all 4 nodes alive", Duration::from_secs(120));
    let (pid, _) = processes_with(&ns).into_iter().find(|(_, cmd)| cmd.contains("timeless-plant")).expect("plant");
    signal(pid, libc::SIGKILL);
    let status = run.finish(Duration::from_secs(20));
    assert!(!status.success());
    assert!(run.output().contains("node `plant` died"), "{}", run.output());
    assert!(processes_with(&ns).is_empty(), "orphans: {:?}", processes_with(&ns));
}

#[test]
fn an_on_failure_learner_restarts_and_resumes_without_losing_samples() {
    let (dir, ns) = scratch("resume");
    let file = launch_file(&dir, "resume", "wall", "restart = \"on-failure\"\nmax_restarts = 2");
    let runs = dir.join("runs");
    let mut run = Launched::start(&file, &ns, &runs, &["--episodes", "5"]);
    run.wait_for("[learner]       1 ", Duration::from_secs(120));
    let (pid, _) = processes_with(&ns).into_iter().find(|(_, cmd)| cmd.contains("timeless-learner")).expect("learner");
    signal(pid, libc::SIGKILL);
    let ckpt = runs.join("latest/learner/checkpoint.json");
    let before: serde_json::Value = serde_json::from_slice(&std::fs::read(&ckpt).unwrap()).unwrap();
    let status = run.finish(Duration::from_secs(240));
    assert!(status.success(), "{}", run.output());
    assert!(run.output().contains("restart 1/2"), "{}", run.output());
    assert!(run.output().contains("resumed from checkpoint"), "{}", run.output());
    let after: serde_json::Value = serde_json::from_slice(&std::fs::read(&ckpt).unwrap()).unwrap();
    let (b, a) = (before["transitions"].as_array().unwrap(), after["transitions"].as_array().unwrap());
    assert!(!b.is_empty() && a.len() > b.len(), "{} then {}", b.len(), a.len());
    assert_eq!(&a[..b.len()], &b[..], "checkpointed samples were lost or changed");
    assert_eq!(after["episodes"], 5);
}

#[test]
fn malformed_bytes_on_every_topic_crash_no_node() {
    let (dir, ns) = scratch("garbage");
    let file = launch_file(&dir, "garbage", "sim", "");
    let mut run = Launched::start(&file, &ns, &dir.join("runs"), &["--episodes", "6"]);
    let line = run.wait_for("embedded zenoh router on", Duration::from_secs(60));
    let endpoint = line.rsplit(' ').next().unwrap().to_string();
    run.wait_for("all 4 nodes alive", Duration::from_secs(120));
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        let mut config = zenoh::Config::default();
        config.insert_json5("mode", "\"client\"").unwrap();
        config.insert_json5("scouting/multicast/enabled", "false").unwrap();
        config.insert_json5("connect/endpoints", &format!("[\"{endpoint}\"]")).unwrap();
        let session = zenoh::open(config).await.unwrap();
        let keys = timeless_msgs::Keys::new(&ns).unwrap();
        let good = timeless_msgs::encode(&timeless_msgs::Clock { header: timeless_msgs::Header::new(0, 0.0), t: 0.0 });
        let topics =
            [keys.plant_state(), keys.obs(), keys.cmd(), keys.policy(), keys.episode(), keys.eval(), keys.clock()];
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        for round in 0..30 {
            for topic in &topics {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                let random: Vec<u8> =
                    (0..(state % 64) as usize).map(|i| (state >> (i % 8 * 8)) as u8 ^ i as u8).collect();
                let truncated = good[..(round % good.len()).max(1)].to_vec();
                session.put(topic.as_str(), random).await.unwrap();
                session.put(topic.as_str(), truncated).await.unwrap();
            }
            for q in [keys.spec(), keys.reset(), keys.sample()] {
                let _ =
                    session.get(q.as_str()).payload(vec![0xffu8, 0x00, 0x13]).timeout(Duration::from_millis(200)).await;
            }
        }
        session.close().await.unwrap();
    });
    let status = run.finish(Duration::from_secs(240));
    assert!(status.success(), "{}", run.output());
    let out = run.output();
    for node in ["plant", "perception", "controller", "learner"] {
        assert!(out.contains(&format!("[{node}]")) && out.contains("shutting down"), "{out}");
    }
    assert!(out.contains("dropped malformed message"), "{out}");
    let counted: Vec<u64> = out
        .lines()
        .filter(|l| l.contains("shutting down"))
        .filter_map(|l| l.split("malformed=").nth(1)?.split_whitespace().next()?.parse().ok())
        .collect();
    assert_eq!(counted.len(), 4, "{out}");
    assert!(counted.iter().all(|&c| c > 0), "every node counted malformed messages: {counted:?}");
}

#[test]
fn bad_values_exit_2_naming_the_field() {
    let (dir, ns) = scratch("bad");
    let cases = [
        ("[plant]\nn = 0", "`n`"),
        ("[perception]\nerr = 0.5", "`err`"),
        ("[perception]\nintervals = \"gaussian\"", "`intervals`"),
        ("[learner]\nmethod = \"pg\"", "`method`"),
    ];
    for (i, (patch, field)) in cases.iter().enumerate() {
        let base = std::fs::read_to_string(launch_file(&dir, "bad", "sim", "")).unwrap();
        // Replace the node's table header line with the patched table (TOML forbids duplicates).
        let (table, body) = patch.split_once('\n').unwrap();
        let (key, _) = body.split_once(" = ").unwrap();
        let text: String = base
            .lines()
            .filter(|l| !l.starts_with(&format!("{key} = ")))
            .map(|l| if l == table { format!("{table}\n{body}") } else { l.to_string() })
            .collect::<Vec<_>>()
            .join("\n");
        let file = dir.join(format!("bad{i}.toml"));
        std::fs::write(&file, text).unwrap();
        let mut run = Launched::start(&file, &format!("{ns}-{i}"), &dir.join("runs"), &[]);
        let status = run.finish(Duration::from_secs(60));
        assert_eq!(status.code(), Some(2), "{patch}: {}", run.output());
        assert!(run.output().contains(field), "{patch} should name {field}: {}", run.output());
    }
    let neg_dt = dir.join("negdt.toml");
    std::fs::write(
        &neg_dt,
        std::fs::read_to_string(launch_file(&dir, "bad", "sim", "")).unwrap().replace("dt = 0.01", "dt = -0.01"),
    )
    .unwrap();
    let mut run = Launched::start(&neg_dt, &ns, &dir.join("runs"), &[]);
    assert_eq!(run.finish(Duration::from_secs(30)).code(), Some(2));
    assert!(run.output().contains("`dt`"), "{}", run.output());
    let mut run = Launched::start(&dir.join("missing.toml"), &ns, &dir.join("runs"), &[]);
    assert_eq!(run.finish(Duration::from_secs(30)).code(), Some(2));
    assert!(run.output().contains("launch file"), "{}", run.output());
    assert!(processes_with(&ns).is_empty());
}

#[test]
fn the_controller_watchdog_sends_the_safe_command_when_observations_stop() {
    let (dir, ns) = scratch("watchdog");
    let file = launch_file(&dir, "watchdog", "wall", "");
    let mut run = Launched::start(&file, &ns, &dir.join("runs"), &["--episodes", "100"]);
    run.wait_for("[learner]       0 ", Duration::from_secs(120));
    // Freeze perception: observations stop, but no process dies.
    let (pid, _) =
        processes_with(&ns).into_iter().find(|(_, c)| c.contains("timeless-perception")).expect("perception");
    signal(pid, libc::SIGSTOP);
    run.wait_for("safe command", Duration::from_secs(10));
    signal(pid, libc::SIGCONT);
    signal(run.child.id(), libc::SIGINT);
    run.finish(Duration::from_secs(10));
    assert!(processes_with(&ns).is_empty(), "orphans: {:?}", processes_with(&ns));
}

#[test]
fn connect_uses_an_external_router_instead_of_the_embedded_one() {
    let (dir, ns) = scratch("connect");
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let rt = tokio::runtime::Runtime::new().unwrap();
    let _router = rt.block_on(async {
        let mut config = zenoh::Config::default();
        config.insert_json5("mode", "\"router\"").unwrap();
        config.insert_json5("scouting/multicast/enabled", "false").unwrap();
        config.insert_json5("listen/endpoints", &format!("[\"{endpoint}\"]")).unwrap();
        zenoh::open(config).await.unwrap()
    });
    let file = launch_file(&dir, "connect", "sim", "");
    let mut run = Launched::start(&file, &ns, &dir.join("runs"), &["--episodes", "2", "--connect", &endpoint]);
    assert!(run.finish(Duration::from_secs(120)).success(), "{}", run.output());
    assert!(!run.output().contains("embedded zenoh router"), "{}", run.output());
    assert_eq!(eval_rows(&dir.join("runs")).len(), 2, "the episodes ran through the external router");
}
