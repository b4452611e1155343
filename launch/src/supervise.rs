//! The launcher's run: router, children, liveliness, heartbeats, stop within 2 s.

use std::collections::{HashMap, HashSet};
use std::path::Path;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::{anyhow, bail, Context, Result};
use timeless_msgs::{decode, Heartbeat, Keys};
use timeless_node::{SessionConfig, UsageError};
use tokio::sync::mpsc;
use zenoh::sample::SampleKind;

use crate::certs::StackCertificates;
use crate::child::{Exit, Supervisor};
use crate::file::{LaunchFile, NodeSpec};
use crate::secrets::Secrets;
use crate::stuck::HeartbeatWatch;
use crate::Cli;

fn timestamp() -> String {
    let secs = SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_secs()) as i64;
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    // Civil date from days since 1970-01-01 (Howard Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!("{y:04}{m:02}{d:02}-{:02}{:02}{:02}", rem / 3600, rem / 60 % 60, rem % 60)
}

/// Checks that every node binary exists; under `cargo run`, builds the missing ones first.
fn ensure_binaries(file: &LaunchFile, bin_dir: &Path) -> Result<()> {
    let missing: Vec<String> = file
        .nodes
        .iter()
        .filter(|n| n.command.is_none())
        .map(|n| format!("timeless-{}", n.kind))
        .filter(|b| !bin_dir.join(b).exists())
        .collect();
    if missing.is_empty() {
        return Ok(());
    }
    let Some(cargo) = std::env::var_os("CARGO") else {
        bail!(
            "{} not found in {}: build them (cargo build --release --workspace)",
            missing.join(", "),
            bin_dir.display()
        );
    };
    eprintln!("[launch] building {}", missing.join(", "));
    let release = bin_dir.file_name().is_some_and(|n| n == "release");
    let mut cmd = std::process::Command::new(cargo);
    cmd.arg("build");
    if release {
        cmd.arg("--release");
    }
    for b in &missing {
        cmd.args(["-p", b]);
    }
    if !cmd.status().context("running cargo build")?.success() {
        bail!("cargo build of {} failed", missing.join(", "));
    }
    Ok(())
}

fn free_port() -> Result<u16> {
    let listener = std::net::TcpListener::bind("127.0.0.1:0").context("finding a free port")?;
    Ok(listener.local_addr()?.port())
}

fn running(pid: u32) -> bool {
    // SAFETY: signal 0 only checks that the process exists.
    let exists = unsafe { libc::kill(pid as i32, 0) } == 0;
    exists
        && std::fs::read_to_string(format!("/proc/{pid}/stat")).is_ok_and(|s| s.split_whitespace().nth(2) != Some("Z"))
}

fn kill(pid: u32, signal: i32) {
    // SAFETY: kill(2) on a child pid this launcher started; no memory is touched.
    unsafe { libc::kill(pid as i32, signal) };
}

/// The run's credentials and where its sessions' configurations go.
struct StackAuth {
    secrets: Secrets,
    sessions: std::path::PathBuf,
}

impl StackAuth {
    /// Writes the configuration file of session `user`; returns its path.
    fn session_file(&self, user: &str) -> Result<std::path::PathBuf> {
        self.secrets.write_session(user, user != "probe", &self.sessions)
    }
}

/// `None` without auth; else the shared set of `--secrets`, or fresh ones for this run.
fn stack_secrets(cli: &Cli, file: &LaunchFile, run_dir: &Path) -> Result<Option<StackAuth>> {
    if !file.auth {
        if file.tls {
            return Err(UsageError::new(
                "tls",
                "tls = true needs auth = true (the run's certificates live with its credentials)",
            )
            .into());
        }
        return Ok(None);
    }
    if let Some(node) = file.nodes.iter().find(|n| n.flags.iter().any(|(k, _)| k == "zenoh-config")) {
        return Err(UsageError::new(
            "auth",
            format!("{}.zenoh_config and auth = true: the launcher writes each node's Zenoh config; set auth = false to use your own", node.name),
        )
        .into());
    }
    let sessions = run_dir.join("secrets");
    let mut secrets = match (&cli.secrets, &cli.connect) {
        (Some(dir), _) => Secrets::read(dir).map_err(|e| UsageError::new("secrets", format!("{e:#}")))?,
        (None, Some(_)) => {
            return Err(UsageError::new(
                "auth",
                "an external router (--connect) needs shared credentials: make them with `timeless-launch secrets DIR`, start the router with DIR/router.json5 and pass --secrets DIR (or --no-auth)",
            )
            .into())
        }
        (None, None) => {
            let mut users: Vec<String> = ["router", "launch", "probe"].map(String::from).to_vec();
            users.extend(file.nodes.iter().map(|n| n.user()));
            Secrets::generate(&sessions, &users.iter().map(String::as_str).collect::<Vec<_>>())?
        }
    };
    for node in &file.nodes {
        if !secrets.has(&node.user()) {
            return Err(UsageError::new("secrets", format!("no user `{}` in the credentials", node.user())).into());
        }
    }
    let tls_wanted = file.tls || cli.connect.as_deref().is_some_and(|e| e.starts_with("tls/"));
    if tls_wanted && secrets.tls.is_none() {
        match &cli.secrets {
            Some(dir) => {
                return Err(UsageError::new(
                    "tls",
                    format!(
                        "no certificates in {} (make them with `timeless-launch secrets DIR --tls`)",
                        dir.display()
                    ),
                )
                .into())
            }
            None => secrets.tls = Some(StackCertificates::generate(&sessions, &[])?),
        }
    }
    let auth = StackAuth { secrets, sessions };
    eprintln!(
        "[launch] authentication on (only this run's sessions are admitted): a viewer or a probe joins with ZENOH_CONFIG={}",
        auth.session_file("probe")?.display()
    );
    Ok(Some(auth))
}

/// Whether `--only` entry `only` selects node `name`: its name, `robot/<i>` for that fleet
/// robot's nodes, or `robots` for every robot's.
fn selected(only: &str, name: &str) -> bool {
    only == name
        || (only == "robots" && name.starts_with("robot/"))
        || name.strip_prefix(only).is_some_and(|rest| only.starts_with("robot/") && rest.starts_with('/'))
}

/// Runs the stack; returns the exit code.
pub async fn run(cli: Cli) -> Result<ExitCode> {
    let path = cli.file.clone().ok_or_else(|| UsageError::new("file", "a launch file is needed"))?;
    let mut file = LaunchFile::read(&path)?;
    if cli.no_auth {
        file.auth = false;
    }
    if let Some(ns) = &cli.ns {
        Keys::new(ns).map_err(|e| UsageError::new("ns", e.to_string()))?;
        file.ns = ns.clone();
    }
    if let Some(clock) = cli.clock {
        file.clock = clock;
    }
    if let Some(links) = cli.links {
        file.links = links;
    }
    if cli.no_viz {
        file.nodes.retain(|n| n.name != "viz");
    }
    if let Some(episodes) = cli.episodes {
        let learner = file.nodes.iter_mut().find(|n| n.name == "learner").expect("parsed");
        learner.flags.retain(|(k, _)| k != "episodes");
        learner.flags.push(("episodes".into(), episodes.to_string()));
    }
    let bin_dir = match &cli.bin_dir {
        Some(d) => d.clone(),
        None => {
            std::env::current_exe()?.parent().map(Path::to_path_buf).ok_or_else(|| anyhow!("no executable folder"))?
        }
    };
    for name in &cli.only {
        if !file.nodes.iter().any(|n| selected(name, &n.name)) {
            let known: Vec<&str> = file.nodes.iter().map(|n| n.name.as_str()).collect();
            return Err(UsageError::new(
                "only",
                format!("no node `{name}` in the launch file (it has {})", known.join(", ")),
            )
            .into());
        }
    }
    ensure_binaries(&file, &bin_dir)?;
    let run_dir = cli.runs_dir.join(format!("{}-{}", file.name, timestamp()));
    std::fs::create_dir_all(&run_dir).with_context(|| format!("creating {}", run_dir.display()))?;
    let latest = cli.runs_dir.join("latest");
    let _ = std::fs::remove_file(&latest);
    let _ = std::os::unix::fs::symlink(run_dir.file_name().expect("named"), &latest);
    eprintln!("[launch] run folder {}", run_dir.display());
    if let Some(viz) = file.nodes.iter_mut().find(|n| n.name == "viz") {
        viz.flags.extend(cli.rerun.iter().map(|t| ("rerun".to_string(), t.clone())));
        // The launcher's default: the run's recording next to its logs, also when streaming live.
        let saves = viz.flags.iter().any(|(k, v)| k == "rerun" && v.starts_with("save="));
        if !saves {
            viz.flags.push(("rerun".into(), format!("save={}", run_dir.join("run.rrd").display())));
        }
        viz.flags.push(("recording".into(), run_dir.file_name().expect("named").to_string_lossy().into_owned()));
    }
    // The learner starts once every node is up, viz included, so the recording has every episode;
    // after that only the control path can pause an episode.
    let everyone: Vec<String> = file.nodes.iter().map(|n| n.name.clone()).filter(|n| n != "learner").collect();
    if let Some(learner) = file.nodes.iter_mut().find(|n| n.name == "learner") {
        learner.flags.push(("wait-for".into(), everyone.join(",")));
    }

    let auth = stack_secrets(&cli, &file, &run_dir)?;
    // The embedded router, or the external one.
    let (endpoint, _router) = match &cli.connect {
        Some(ep) => (ep.clone(), None),
        None => {
            let port = if file.port == 0 { free_port()? } else { file.port };
            let scheme = if file.tls { "tls" } else { "tcp" };
            let endpoint = format!("{scheme}/127.0.0.1:{port}");
            let mut config = SessionConfig::router(&endpoint);
            if let Some(auth) = &auth {
                config.file = Some(auth.session_file("router")?);
                crate::refusals::RefusalLog::install();
            }
            let router = zenoh::open(config.build()?)
                .await
                .map_err(|e| anyhow!("{e}"))
                .context("starting the embedded router")?;
            eprintln!("[launch] embedded zenoh router on {endpoint}");
            (endpoint, Some(router))
        }
    };
    let mut own = SessionConfig::client(&endpoint);
    if let Some(auth) = &auth {
        own.file = Some(auth.session_file("launch")?);
    }
    let session = zenoh::open(own.build()?).await.map_err(|e| anyhow!("{e}")).context("connecting the launcher")?;
    let keys = Keys::new(&file.ns).map_err(|e| anyhow!("{e}"))?;
    let alive =
        session.liveliness().declare_subscriber(keys.alive_fleet()).history(true).await.map_err(|e| anyhow!("{e}"))?;
    let beats = session.declare_subscriber(keys.heartbeat_fleet()).await.map_err(|e| anyhow!("{e}"))?;

    let (exit_tx, mut exit_rx) = mpsc::unbounded_channel::<Exit>();
    let stopping = Arc::new(AtomicBool::new(false));
    let (pid_tx, mut pid_rx) = mpsc::unbounded_channel::<(String, Option<u32>)>();
    let mut supervisors = Vec::new();
    let local: Vec<NodeSpec> = file
        .nodes
        .iter()
        .filter(|n| cli.only.is_empty() || cli.only.iter().any(|o| selected(o, &n.name)))
        .cloned()
        .collect();
    let learner_here = local.iter().any(|n| n.name == "learner");
    let mut finished = HashSet::new();
    for node in local.clone() {
        let mut common = vec![
            ("connect".to_string(), endpoint.clone()),
            ("ns".to_string(), file.ns.clone()),
            ("clock".to_string(), file.clock.name().to_string()),
        ];
        if file.links == crate::file::Links::Peer && !node.flags.iter().any(|(k, _)| k == "mode") {
            // Direct links between the nodes, on ports of loopback only.
            common.push(("mode".into(), "peer".into()));
            let scheme = if file.tls { "tls" } else { "tcp" };
            common.push(("listen".into(), format!("{scheme}/127.0.0.1:0")));
        }
        if let Some(auth) = &auth {
            common.push(("zenoh-config".into(), auth.session_file(&node.user())?.display().to_string()));
        }
        let ctx = Supervisor {
            node,
            common,
            bin_dir: bin_dir.clone(),
            run_dir: run_dir.clone(),
            exit_tx: exit_tx.clone(),
            pid_tx: pid_tx.clone(),
            stopping: stopping.clone(),
        };
        supervisors.push(tokio::spawn(ctx.supervise()));
    }

    let mut up = HashSet::new();
    let mut pids: HashMap<String, u32> = HashMap::new();
    let mut watch = HeartbeatWatch::default();
    let origin = Instant::now();
    let deadline = tokio::time::Instant::now() + Duration::from_secs(120);
    let mut check = tokio::time::interval(Duration::from_millis(100));
    let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?;
    // Streams created once: a signal between two polls of a select loop is not lost.
    let mut int = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::interrupt())?;
    let mut all_up_once = false;
    let outcome: Result<Exit, &'static str> = loop {
        tokio::select! {
            sample = alive.recv_async() => {
                let Ok(sample) = sample else { break Err("the launcher's session closed") };
                if let Some(node) = keys.fleet_node_of(sample.key_expr().as_str()) {
                    match sample.kind() {
                        SampleKind::Put => {
                            if up.insert(node.clone()) && up.len() == file.nodes.len() {
                                eprintln!("[launch] all {} nodes alive", up.len());
                                all_up_once = true;
                            }
                        }
                        SampleKind::Delete => {
                            eprintln!("[launch] {node} lost its liveliness token");
                            up.remove(&node);
                        }
                    }
                }
            }
            sample = beats.recv_async() => {
                let Ok(sample) = sample else { break Err("the launcher's session closed") };
                // Heartbeats are the launcher's own input: anything else on the key is ignored.
                if let Ok(mut beat) = decode::<Heartbeat>(&sample.payload().to_bytes()) {
                    // A fleet robot's node says `plant`; the launcher knows it as `robot/<i>/plant`.
                    let named = keys.fleet_node_of_heartbeat(sample.key_expr().as_str());
                    if let Some(name) = named.filter(|n| n.rsplit('/').next() == Some(beat.node.as_str())) {
                        beat.node = name;
                        let pid = pids.get(&beat.node).copied();
                        watch.beat(origin.elapsed().as_secs_f64(), &beat, pid);
                    }
                }
            }
            _ = check.tick() => {
                for (node, pid, why) in watch.stuck(origin.elapsed().as_secs_f64(), running) {
                    eprintln!("[launch] {node} is stuck ({why}): killing it for a restart");
                    watch.forget(&node);
                    kill(pid, libc::SIGKILL);
                }
            }
            Some((node, pid)) = pid_rx.recv() => {
                watch.forget(&node);
                match pid {
                    Some(pid) => { pids.insert(node, pid); }
                    None => { pids.remove(&node); }
                }
            }
            Some(exit) = exit_rx.recv() => match exit {
                Exit::Finished { node } => {
                    finished.insert(node);
                    // Without a local learner the run is over once every local node is.
                    if !learner_here && finished.len() == local.len() {
                        break Ok(Exit::Done);
                    }
                }
                // The recorder is an observer: the run goes on without it.
                Exit::Failed { node, code } if node == "viz" => {
                    eprintln!("[launch] viz failed for good ({code:?}); the run goes on without a recording");
                }
                exit => break Ok(exit),
            },
            _ = tokio::time::sleep_until(deadline), if !all_up_once => break Err("not every node came up within 120 s"),
            _ = int.recv() => break Err("interrupted"),
            _ = term.recv() => break Err("terminated"),
        }
    };
    while let Ok((node, pid)) = pid_rx.try_recv() {
        match pid {
            Some(pid) => pids.insert(node, pid),
            None => pids.remove(&node),
        };
    }
    // One death often takes others with it: name every node that died around the same moment.
    let mut also_failed = Vec::new();
    if let Ok(Exit::Failed { .. }) = &outcome {
        let grace = tokio::time::Instant::now() + Duration::from_millis(300);
        while let Ok(Some(exit)) = tokio::time::timeout_at(grace, exit_rx.recv()).await {
            if let Exit::Failed { node, code } = exit {
                also_failed.push((node, code));
            }
        }
    }
    // Stop: no more restarts; children that got Shutdown exit by themselves, the rest get
    // SIGTERM then SIGKILL; then wait for the supervisors so every last log line is forwarded.
    stopping.store(true, Ordering::SeqCst);
    if matches!(outcome, Ok(Exit::Done)) {
        let settle = tokio::time::Instant::now() + Duration::from_millis(1000);
        for s in &mut supervisors {
            let _ = tokio::time::timeout_at(settle, s).await;
        }
        supervisors.retain(|s| !s.is_finished());
    }
    stop_all(&pids).await;
    let flush = tokio::time::Instant::now() + Duration::from_millis(300);
    for s in &mut supervisors {
        if s.is_finished() || tokio::time::timeout_at(flush, &mut *s).await.is_err() {
            s.abort();
        }
    }
    let _ = session.close().await;
    for file_name in ["results.json", "eval.csv"] {
        let _ = std::fs::copy(run_dir.join("learner").join(file_name), run_dir.join(file_name));
    }
    match outcome {
        Ok(Exit::Done | Exit::Finished { .. }) => {
            eprintln!("[launch] done: {}", run_dir.display());
            Ok(ExitCode::SUCCESS)
        }
        Ok(Exit::Failed { node, code }) => {
            let describe = |c: Option<i32>| c.map_or("killed by a signal".into(), |c| format!("exit code {c}"));
            eprintln!("[launch] node `{node}` died ({}); stopped the stack", describe(code));
            for (other, c) in also_failed {
                eprintln!("[launch] node `{other}` died too ({})", describe(c));
            }
            Ok(if code == Some(2) { ExitCode::from(2) } else { ExitCode::FAILURE })
        }
        Err("interrupted") | Err("terminated") => {
            eprintln!("[launch] stopped");
            Ok(ExitCode::from(130))
        }
        Err(why) => bail!(why),
    }
}

/// SIGTERM to every child, SIGKILL to those still running after 1.4 s.
async fn stop_all(pids: &HashMap<String, u32>) {
    for pid in pids.values() {
        kill(*pid, libc::SIGTERM);
    }
    let deadline = tokio::time::Instant::now() + Duration::from_millis(1400);
    loop {
        let alive: Vec<_> = pids.iter().filter(|(_, pid)| running(**pid)).collect();
        if alive.is_empty() {
            return;
        }
        if tokio::time::Instant::now() >= deadline {
            for (name, pid) in alive {
                eprintln!("[launch] {name} did not stop: SIGKILL");
                kill(*pid, libc::SIGKILL);
            }
            return;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

#[cfg(test)]
mod tests {
    use super::selected;

    #[test]
    fn only_selects_a_node_a_robot_or_every_robot() {
        assert!(selected("plant", "plant"));
        assert!(selected("robot/1/plant", "robot/1/plant"));
        assert!(selected("robot/1", "robot/1/plant") && selected("robot/1", "robot/1/controller"));
        assert!(!selected("robot/1", "robot/10/plant"), "robot 1 is not robot 10");
        assert!(selected("robots", "robot/3/perception") && !selected("robots", "learner"));
        assert!(!selected("plant", "robot/0/plant") && !selected("learn", "learner"));
    }
}
