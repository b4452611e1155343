//! Child processes: start, prefix their output, restart on failure, stop within 2 s.

use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::process::{ExitCode, Stdio};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use anyhow::{anyhow, bail, Context, Result};
use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
use tokio::process::{Child, Command};
use tokio::sync::mpsc;
use zenoh::sample::SampleKind;

use crate::file::{LaunchFile, NodeSpec, Restart};
use crate::Cli;

/// What a child's supervisor reports.
enum Exit {
    /// The learner finished the experiment.
    Done,
    /// A node died for good.
    Failed { node: String, code: Option<i32> },
}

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
    let missing: Vec<String> =
        file.nodes.iter().map(|n| format!("timeless-{}", n.name)).filter(|b| !bin_dir.join(b).exists()).collect();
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
    let status = cmd.status().context("running cargo build")?;
    if !status.success() {
        bail!("cargo build of {} failed", missing.join(", "));
    }
    Ok(())
}

fn free_port() -> Result<u16> {
    let listener = std::net::TcpListener::bind("127.0.0.1:0").context("finding a free port")?;
    Ok(listener.local_addr()?.port())
}

/// Runs the stack; returns the exit code.
pub async fn run(cli: Cli) -> Result<ExitCode> {
    let mut file = LaunchFile::read(&cli.file)?;
    if let Some(ns) = &cli.ns {
        timeless_msgs::Keys::new(ns).map_err(|e| anyhow!("invalid value for `ns`: {e}"))?;
        file.ns = ns.clone();
    }
    if let Some(clock) = &cli.clock {
        if !matches!(clock.as_str(), "wall" | "sim") {
            bail!("invalid value for `clock`: `{clock}` (expected wall or sim)");
        }
        file.clock = clock.clone();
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
    ensure_binaries(&file, &bin_dir)?;
    let run_dir = cli.runs_dir.join(format!("{}-{}", file.name, timestamp()));
    std::fs::create_dir_all(&run_dir).with_context(|| format!("creating {}", run_dir.display()))?;
    let latest = cli.runs_dir.join("latest");
    let _ = std::fs::remove_file(&latest);
    let _ = std::os::unix::fs::symlink(run_dir.file_name().expect("named"), &latest);
    eprintln!("[launch] run folder {}", run_dir.display());

    // The embedded router, or the external one.
    let (endpoint, _router) = match &cli.connect {
        Some(ep) => (ep.clone(), None),
        None => {
            let port = if file.port == 0 { free_port()? } else { file.port };
            let endpoint = format!("tcp/127.0.0.1:{port}");
            let mut config = zenoh::Config::default();
            let set = |c: &mut zenoh::Config, k: &str, v: &str| {
                c.insert_json5(k, v).map_err(|e| anyhow!("zenoh config `{k}`: {e}"))
            };
            set(&mut config, "mode", "\"router\"")?;
            set(&mut config, "scouting/multicast/enabled", "false")?;
            set(&mut config, "listen/endpoints", &format!("[\"{endpoint}\"]"))?;
            set(&mut config, "connect/endpoints", "[]")?;
            let router =
                zenoh::open(config).await.map_err(|e| anyhow!("{e}")).context("starting the embedded router")?;
            eprintln!("[launch] embedded zenoh router on {endpoint}");
            (endpoint, Some(router))
        }
    };
    let session = {
        let mut config = zenoh::Config::default();
        let set = |c: &mut zenoh::Config, k: &str, v: &str| {
            c.insert_json5(k, v).map_err(|e| anyhow!("zenoh config `{k}`: {e}"))
        };
        set(&mut config, "mode", "\"client\"")?;
        set(&mut config, "scouting/multicast/enabled", "false")?;
        set(&mut config, "connect/endpoints", &format!("[\"{endpoint}\"]"))?;
        zenoh::open(config).await.map_err(|e| anyhow!("{e}")).context("connecting the launcher")?
    };
    let keys = timeless_msgs::Keys::new(&file.ns).map_err(|e| anyhow!("{e}"))?;
    let alive =
        session.liveliness().declare_subscriber(keys.alive_all()).history(true).await.map_err(|e| anyhow!("{e}"))?;

    let (exit_tx, mut exit_rx) = mpsc::unbounded_channel::<Exit>();
    let stopping = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let (pid_tx, mut pid_rx) = mpsc::unbounded_channel::<(String, u32)>();
    let mut supervisors = Vec::new();
    for node in file.nodes.clone() {
        let common = vec![
            ("connect".to_string(), endpoint.clone()),
            ("ns".to_string(), file.ns.clone()),
            ("clock".to_string(), file.clock.clone()),
        ];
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

    // Wait for every liveliness token (or an early death).
    let mut up = HashSet::new();
    let mut pids: Vec<(String, u32)> = Vec::new();
    let deadline = tokio::time::Instant::now() + Duration::from_secs(120);
    let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?;
    // Streams created once: a signal between two polls of a select loop is not lost.
    let mut int = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::interrupt())?;
    let outcome: Result<Exit, &'static str> = loop {
        tokio::select! {
            sample = alive.recv_async() => {
                let Ok(sample) = sample else { break Err("the launcher's session closed") };
                if let Some(node) = keys.node_of(sample.key_expr().as_str()) {
                    match sample.kind() {
                        SampleKind::Put => {
                            if up.insert(node.to_string()) && up.len() == file.nodes.len() {
                                eprintln!("[launch] all {} nodes alive", up.len());
                            }
                        }
                        SampleKind::Delete => {
                            eprintln!("[launch] {node} lost its liveliness token");
                            up.remove(node);
                        }
                    }
                }
            }
            Some(p) = pid_rx.recv() => {
                pids.retain(|(n, _)| n != &p.0);
                pids.push(p);
            }
            Some(exit) = exit_rx.recv() => break Ok(exit),
            _ = tokio::time::sleep_until(deadline), if up.len() < file.nodes.len() => break Err("not every node came up within 120 s"),
            _ = int.recv() => break Err("interrupted"),
            _ = term.recv() => break Err("terminated"),
        }
    };
    while let Ok(p) = pid_rx.try_recv() {
        pids.retain(|(n, _)| n != &p.0);
        pids.push(p);
    }
    // One death often takes others with it (their queries fail): name every node that died
    // around the same moment, not just whichever exit was reaped first.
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
    stopping.store(true, std::sync::atomic::Ordering::SeqCst);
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
        Ok(Exit::Done) => {
            eprintln!("[launch] done: {}", run_dir.display());
            Ok(ExitCode::SUCCESS)
        }
        Ok(Exit::Failed { node, code }) => {
            eprintln!(
                "[launch] node `{node}` died ({}); stopped the stack",
                code.map_or("killed by a signal".into(), |c| format!("exit code {c}"))
            );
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
async fn stop_all(pids: &[(String, u32)]) {
    for (_, pid) in pids {
        // SAFETY: kill(2) on a child pid we started; no memory is touched.
        unsafe { libc::kill(*pid as i32, libc::SIGTERM) };
    }
    let deadline = tokio::time::Instant::now() + Duration::from_millis(1400);
    loop {
        // SAFETY: signal 0 only checks that the process exists.
        let alive: Vec<_> =
            pids.iter().filter(|(_, pid)| unsafe { libc::kill(*pid as i32, 0) } == 0 && !is_zombie(*pid)).collect();
        if alive.is_empty() {
            return;
        }
        if tokio::time::Instant::now() >= deadline {
            for (name, pid) in alive {
                eprintln!("[launch] {name} did not stop: SIGKILL");
                // SAFETY: as above.
                unsafe { libc::kill(*pid as i32, libc::SIGKILL) };
            }
            return;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

fn is_zombie(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .map(|s| s.split_whitespace().nth(2) == Some("Z"))
        .unwrap_or(true)
}

/// Starts one node, forwards its output, restarts it per its policy.
struct Supervisor {
    node: NodeSpec,
    common: Vec<(String, String)>,
    bin_dir: PathBuf,
    run_dir: PathBuf,
    exit_tx: mpsc::UnboundedSender<Exit>,
    pid_tx: mpsc::UnboundedSender<(String, u32)>,
    stopping: std::sync::Arc<std::sync::atomic::AtomicBool>,
}

impl Supervisor {
    fn spawn(&self, restarted: bool) -> Result<Child> {
        let name = &self.node.name;
        let mut cmd = Command::new(self.bin_dir.join(format!("timeless-{name}")));
        let mut args: Vec<(String, String)> = self.common.clone();
        args.extend(self.node.flags.iter().cloned());
        if name == "learner" {
            args.push(("out".into(), self.run_dir.join("learner").display().to_string()));
            if restarted {
                args.push(("resume".into(), String::new()));
            }
        }
        for (k, v) in &args {
            cmd.arg(format!("--{k}"));
            if !v.is_empty() {
                cmd.arg(v);
            }
        }
        cmd.stdout(Stdio::piped()).stderr(Stdio::piped()).stdin(Stdio::null()).kill_on_drop(true);
        // SAFETY: prctl in the forked child before exec; it only sets the parent-death signal,
        // so no child outlives a launcher that is killed.
        unsafe {
            cmd.pre_exec(|| {
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
                Ok(())
            });
        }
        cmd.spawn().with_context(|| format!("starting timeless-{name}"))
    }

    async fn supervise(self) {
        let name = self.node.name.clone();
        let log_path = self.run_dir.join(format!("{name}.log"));
        let mut restarts = 0u32;
        loop {
            let mut child = match self.spawn(restarts > 0) {
                Ok(c) => c,
                Err(e) => {
                    eprintln!("[launch] {e:#}");
                    let _ = self.exit_tx.send(Exit::Failed { node: name.clone(), code: None });
                    return;
                }
            };
            if let Some(pid) = child.id() {
                let _ = self.pid_tx.send((name.clone(), pid));
            }
            let log = tokio::fs::OpenOptions::new().create(true).append(true).open(&log_path).await.ok();
            let log = std::sync::Arc::new(tokio::sync::Mutex::new(log));
            let forward = |stream: Box<dyn tokio::io::AsyncRead + Unpin + Send>, to_stdout: bool| {
                let (name, log) = (name.clone(), log.clone());
                tokio::spawn(async move {
                    let mut lines = BufReader::new(stream).lines();
                    while let Ok(Some(line)) = lines.next_line().await {
                        if to_stdout {
                            println!("[{name}] {line}");
                        } else {
                            eprintln!("[{name}] {line}");
                        }
                        if let Some(f) = log.lock().await.as_mut() {
                            let _ = f.write_all(format!("{line}\n").as_bytes()).await;
                        }
                    }
                })
            };
            let out = forward(Box::new(child.stdout.take().expect("piped")), true);
            let err = forward(Box::new(child.stderr.take().expect("piped")), false);
            let status = child.wait().await;
            let _ = tokio::join!(out, err);
            let code = status.as_ref().ok().and_then(|s| s.code());
            if code == Some(0) {
                if name == "learner" {
                    let _ = self.exit_tx.send(Exit::Done);
                }
                return;
            }
            match self.node.restart {
                _ if self.stopping.load(std::sync::atomic::Ordering::SeqCst) => return,
                Restart::OnFailure(max) if restarts < max && code != Some(2) => {
                    restarts += 1;
                    eprintln!("[launch] {name} died ({code:?}); restart {restarts}/{max}");
                }
                _ => {
                    let _ = self.exit_tx.send(Exit::Failed { node: name.clone(), code });
                    return;
                }
            }
        }
    }
}
