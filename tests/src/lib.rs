//! Helpers for the end-to-end tests: find the binaries, write launch files, watch output.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

pub use timeless_launch::{Clock, LaunchSpec};
pub use timeless_record::RunResult;

/// The folder holding the workspace's binaries (the test executable lives in its `deps/`).
pub fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable");
    let dir = exe.parent().and_then(Path::parent).expect("target/<profile>").to_path_buf();
    for name in [
        "timeless-launch",
        "timeless-plant",
        "timeless-perception",
        "timeless-controller",
        "timeless-learner",
        "timeless-viz",
    ] {
        assert!(
            dir.join(name).exists(),
            "{} missing: run `cargo build --release --workspace` before the tests (see README)",
            dir.join(name).display()
        );
    }
    dir
}

/// A fresh scratch folder and a namespace unique to this test and process.
pub fn scratch(test: &str) -> (PathBuf, String) {
    let ns = format!("e2e-{test}-{}", std::process::id());
    let dir = std::env::temp_dir().join(&ns);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch folder");
    (dir, ns)
}

/// The small stack every test starts from: (4, 2), e = 2, CT, 15 episodes, no viz (the viz
/// tests turn it on).
pub fn small_stack(name: &str, clock: Clock) -> LaunchSpec {
    LaunchSpec::new(name, clock)
        .with_viz(false)
        .dt(0.01)
        .set("plant", "n", 4)
        .set("plant", "m", 2)
        .set("plant", "seed", 3)
        .set("perception", "intervals", "uniform")
        .set("perception", "err", 2.0)
        .set("perception", "seed", 1)
        .set("controller", "seed", 2)
        .set("learner", "method", "ct")
        .set("learner", "episodes", 15)
        .set("learner", "seed", 3)
}

/// Writes `spec` into `dir` and returns its path.
pub fn write_launch(dir: &Path, spec: &LaunchSpec) -> PathBuf {
    let path = dir.join(format!("{}.toml", spec.name));
    spec.write(&path).expect("launch file");
    path
}

/// A running launcher whose output lines arrive on a channel.
pub struct Launched {
    /// The launcher process.
    pub child: Child,
    lines: mpsc::Receiver<String>,
    /// Every line seen so far.
    pub seen: Vec<String>,
}

impl Launched {
    /// Starts `timeless-launch FILE --ns NS --runs-dir DIR [args]`.
    pub fn start(file: &Path, ns: &str, runs: &Path, args: &[&str]) -> Self {
        Self::start_in(None, file, ns, runs, args)
    }

    /// [`Launched::start`] inside the network namespace `netns` (`ip netns exec`), if given.
    pub fn start_in(netns: Option<&str>, file: &Path, ns: &str, runs: &Path, args: &[&str]) -> Self {
        let launcher = bin_dir().join("timeless-launch");
        let mut command = match netns {
            Some(netns) => {
                let mut c = Command::new("ip");
                c.args(["netns", "exec", netns]).arg(launcher);
                c
            }
            None => Command::new(launcher),
        };
        command.arg(file).args(["--ns", ns, "--runs-dir"]).arg(runs).args(args);
        Self::spawn(command)
    }

    /// Starts `command` (any process) with its output on the channel.
    pub fn spawn(mut command: Command) -> Self {
        let mut child = command
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("starting {command:?}: {e}"));
        let (tx, lines) = mpsc::channel();
        for stream in [
            Box::new(child.stdout.take().unwrap()) as Box<dyn std::io::Read + Send>,
            Box::new(child.stderr.take().unwrap()),
        ] {
            let tx = tx.clone();
            std::thread::spawn(move || {
                for line in BufReader::new(stream).lines().map_while(Result::ok) {
                    if tx.send(line).is_err() {
                        break;
                    }
                }
            });
        }
        Self { child, lines, seen: Vec::new() }
    }

    /// Waits for a line containing `needle` (the event), up to `timeout`.
    pub fn wait_for(&mut self, needle: &str, timeout: Duration) -> String {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.lines.recv_timeout(left) {
                Ok(line) => {
                    self.seen.push(line.clone());
                    if line.contains(needle) {
                        return line;
                    }
                }
                Err(_) => panic!("no line with {needle:?} within {timeout:?}; output:\n{}", self.seen.join("\n")),
            }
        }
    }

    /// Waits until the learner has reported episode `k` on `learner/report` of namespace `ns`,
    /// as a tool on the run's router would see it (the run's probe credentials), up to `timeout`.
    pub fn wait_for_episode(&mut self, ns: &str, k: u64, timeout: Duration) {
        use zenoh::Wait;
        let session = self.embedded_router().probe_client();
        let keys = timeless_msgs::Keys::new(ns).expect("a valid namespace");
        let reports = session.declare_subscriber(keys.report().key()).wait().expect("the probe may subscribe");
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let Ok(Some(sample)) = reports.recv_timeout(left) else {
                panic!("no report of episode {k} within {timeout:?}; output:\n{}", self.output());
            };
            let report = timeless_msgs::decode::<timeless_msgs::LearnerReport>(&sample.payload().to_bytes());
            if report.is_ok_and(|r| r.episode >= k) {
                return;
            }
        }
    }

    /// Waits for the embedded router's line; returns it with the probe credentials printed before.
    pub fn embedded_router(&mut self) -> Router {
        const ANNOUNCED: &str = "embedded zenoh router on";
        let line = match self.seen.iter().find(|l| l.contains(ANNOUNCED)) {
            Some(line) => line.clone(),
            None => self.wait_for(ANNOUNCED, Duration::from_secs(60)),
        };
        let endpoint = line.rsplit(' ').next().expect("an endpoint").to_string();
        let probe = self.seen.iter().find_map(|l| l.split_once("ZENOH_CONFIG=").map(|(_, p)| PathBuf::from(p.trim())));
        Router { endpoint, probe }
    }

    /// Waits for the launcher to exit (collecting the rest of its output), up to `timeout`.
    pub fn finish(&mut self, timeout: Duration) -> std::process::ExitStatus {
        let deadline = Instant::now() + timeout;
        loop {
            while let Ok(line) = self.lines.try_recv() {
                self.seen.push(line);
            }
            if let Some(status) = self.child.try_wait().expect("wait") {
                // Drain what the reader threads still hold.
                while let Ok(line) = self.lines.recv_timeout(Duration::from_millis(200)) {
                    self.seen.push(line);
                }
                return status;
            }
            assert!(Instant::now() < deadline, "launcher still running after {timeout:?}:\n{}", self.seen.join("\n"));
            if let Ok(line) = self.lines.recv_timeout(Duration::from_millis(50)) {
                self.seen.push(line);
            }
        }
    }

    /// All output so far, one string.
    pub fn output(&self) -> String {
        self.seen.join("\n")
    }
}

/// Pids of live processes whose command line contains `needle` (the unique namespace).
pub fn processes_with(needle: &str) -> Vec<(u32, String)> {
    let mut found = Vec::new();
    for entry in std::fs::read_dir("/proc").into_iter().flatten().flatten() {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<u32>() else { continue };
        let Ok(cmdline) = std::fs::read(entry.path().join("cmdline")) else { continue };
        let text = String::from_utf8_lossy(&cmdline).replace('\0', " ");
        let zombie = std::fs::read_to_string(entry.path().join("stat"))
            .map(|s| s.split_whitespace().nth(2) == Some("Z"))
            .unwrap_or(true);
        if text.contains(needle) && !zombie && pid != std::process::id() {
            found.push((pid, text));
        }
    }
    found
}

/// The record of the newest run in `runs`: its results.json, typed.
pub fn run_record(runs: &Path) -> RunResult {
    let path = runs.join("latest").join("results.json");
    let results = timeless_record::files::read_results(&path).unwrap_or_else(|e| panic!("{e}"));
    results.runs.into_iter().next().expect("results.json has the run")
}

/// Sends a signal to a process.
pub fn signal(pid: u32, sig: i32) {
    // SAFETY: kill(2) on a pid this test found; no memory is touched.
    unsafe { libc::kill(pid as i32, sig) };
}

/// The eval curve of the newest run in `runs`: eval_cost per episode, bit for bit.
pub fn curve(runs: &Path) -> Vec<f64> {
    run_record(runs).episodes.iter().map(|e| e.eval_cost).collect()
}

/// Attempts each episode of the newest run in `runs` needed.
pub fn attempts(runs: &Path) -> Vec<u64> {
    run_record(runs).episodes.iter().map(|e| e.attempts.expect("a stack run counts attempts")).collect()
}

/// The smallest and the largest control interval over every episode of `run`.
pub fn interval_range(run: &RunResult) -> (f64, f64) {
    let all = run.episodes.iter().filter_map(|e| e.intervals);
    all.fold((f64::INFINITY, 0.0f64), |(lo, hi), i| (lo.min(i.min), hi.max(i.max)))
}

/// The learner's checkpoint state of the newest run in `runs`.
pub fn checkpoint_state(runs: &Path) -> serde_json::Value {
    let path = runs.join("latest").join("learner").join("state.json");
    serde_json::from_slice(&std::fs::read(&path).expect("state.json")).expect("state.json parses")
}

/// Runs a stack to its end and returns its output; panics (with the output) if it fails.
pub fn run_to_end(file: &Path, ns: &str, runs: &Path, args: &[&str]) -> String {
    let mut run = Launched::start(file, ns, runs, args);
    let status = run.finish(Duration::from_secs(240));
    assert!(status.success(), "{}", run.output());
    run.output()
}

/// The pid of the live node process `node` of namespace `ns`.
pub fn node_pid(ns: &str, node: &str) -> u32 {
    let bin = format!("timeless-{node}");
    processes_with(ns)
        .into_iter()
        .find(|(_, cmd)| cmd.split_whitespace().next().is_some_and(|exe| exe.ends_with(&bin)))
        .unwrap_or_else(|| panic!("no {node} process in {ns}"))
        .0
}

/// A loopback port nothing listens on right now.
pub fn free_port() -> u16 {
    timeless_node::free_port().expect("a free port")
}

/// A Zenoh client of the stack's router without credentials, as an outside tool would open
/// one (refused where the stack authenticates).
pub fn outside_client(endpoint: &str) -> zenoh::Session {
    try_client(endpoint, None).expect("session")
}

/// A Zenoh client of `endpoint` with the Zenoh configuration file `config` (credentials).
pub fn try_client(endpoint: &str, config: Option<&Path>) -> zenoh::Result<zenoh::Session> {
    use zenoh::Wait;
    let mut session = timeless_node::SessionConfig::client(endpoint);
    session.file = config.map(Path::to_path_buf);
    zenoh::open(session.build().expect("config")).wait()
}

/// A launcher's embedded router, as its log announces it.
#[derive(Debug, Clone)]
pub struct Router {
    /// Its endpoint (tcp/127.0.0.1:port).
    pub endpoint: String,
    /// The probe's credentials (a Zenoh config file), where the run authenticates.
    pub probe: Option<PathBuf>,
}

impl Router {
    /// A client admitted as the run's probe (a plain client without auth).
    pub fn probe_client(&self) -> zenoh::Session {
        try_client(&self.endpoint, self.probe.as_deref()).expect("the probe's session")
    }
}

/// A program the README's set-up installs into the workspace's .venv (the MuJoCo plant, the
/// plant SDK's commands, python itself); panics naming the set-up step when it is missing.
pub fn venv_bin(name: &str) -> PathBuf {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../.venv/bin").join(name);
    assert!(
        path.exists(),
        "{} is missing: python3 -m venv .venv && .venv/bin/pip install ./nodes/plant-sdk ./nodes/plant-mujoco",
        path.display()
    );
    path
}

/// `timeless-plant-check -- <plant…>` run from the workspace root (where launch files' relative
/// commands resolve): whether every check passed, and its report.
pub fn plant_check(plant: &[&str]) -> (bool, String) {
    let out = Command::new(bin_dir().join("timeless-plant-check"))
        .current_dir(Path::new(env!("CARGO_MANIFEST_DIR")).join(".."))
        .arg("--")
        .args(plant)
        .output()
        .expect("running timeless-plant-check");
    let report = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    (out.status.success(), report)
}
