//! `stack-bench`: the stack's transport and real-time figures, each beside a raw-Zenoh baseline
//! measured in the same run with the same method.
//!
//! 1. Hop latency: ping-pong between two processes, one Observation of a 64-dim state
//!    (CBOR, as the nodes send it) at a time, one-way = RTT/2. The pong process is either raw
//!    Zenoh (a callback that republishes the bytes on an express publisher) or the stack's
//!    path (the node shell: decode, queue, state machine, encode, publish). Client → router →
//!    client and peer → peer.
//! 2. Sim time, (8, 8): control steps per second of the whole stack (three messages per
//!    step), `--sim-runs` times per links, each right after the ceiling three raw hops allow
//!    (a ping-pong measured just before it).
//!    Where a step goes: each node's own time per step from its shell's `work_us`.
//! 3. Wall clock at 1 kHz, (64, 8): the plant's observation-to-application delay of every
//!    command and the fraction later than 1 ms, per set of knobs.
//! 4. `--khz-runs` consecutive 1 kHz runs with the launch files' knobs, each right after raw
//!    Zenoh's floor: two raw hops at 1 kHz at the same priority (this process → a raw pong →
//!    back), so a late share can be told the machine's or the stack's.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use timeless_launch::{LaunchSpec, Links};
use timeless_msgs::{encode, Header, Observation};
use timeless_node::{Clock, CommonArgs, Event, Lane, Machine, Mode, SessionConfig, Shell};
use zenoh::Wait;

/// Benchmarks of the timeless stack against raw Zenoh.
#[derive(Debug, Parser)]
#[command(name = "stack-bench", version)]
struct Cli {
    #[command(subcommand)]
    role: Option<Role>,
    /// Round trips per latency measurement.
    #[arg(long, default_value_t = 5_000)]
    messages: usize,
    /// Seconds of 1 kHz control (one episode is 1 s); 0 skips it.
    #[arg(long, default_value_t = 10)]
    seconds: u64,
    /// Episodes of each sim-time throughput run; 0 skips them.
    #[arg(long, default_value_t = 30)]
    sim_episodes: u64,
    /// Sim-time runs per links, each right after its own raw three-hop ceiling (measured with
    /// --messages round trips just before it, so a slow minute shows in both).
    #[arg(long, default_value_t = 3)]
    sim_runs: usize,
    /// Consecutive 1 kHz runs with the launch files' knobs, each beside raw Zenoh's floor at the
    /// same rate and priority; 0 skips them.
    #[arg(long, default_value_t = 5)]
    khz_runs: usize,
}

#[derive(Debug, Subcommand)]
enum Role {
    /// (internal) The pong side of a latency measurement.
    Pong {
        /// Raw Zenoh or the stack's shell.
        #[arg(long, value_enum)]
        path: PongPath,
        /// client (through the router) or peer.
        #[arg(long, value_enum)]
        mode: Mode,
        /// The endpoint to connect to.
        #[arg(long)]
        connect: String,
    },
    /// (internal) Raw Zenoh's two hops at 1 kHz (this process → a raw pong → back), peer links:
    /// the machine's floor for the stack's command delay.
    Floor {
        /// Seconds of 1 kHz sends.
        #[arg(long)]
        seconds: u64,
        /// SCHED_FIFO priority of both processes, as the stack's control path; unset: default.
        #[arg(long)]
        rt_priority: Option<i32>,
    },
}

/// What answers the pings.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum PongPath {
    /// A Zenoh callback republishing the bytes.
    Raw,
    /// The node shell with a one-state machine (wall clock: the machine on its own thread).
    Stack,
    /// The same in sim time, as plant, perception and controller run it: the machine on the
    /// Zenoh thread that received the message (inline delivery).
    Inline,
}

const NS: &str = "bench";

fn keys() -> timeless_msgs::Keys {
    timeless_msgs::Keys::new(NS).expect("valid")
}

/// Where the pong side answers: an observation topic of its own (robot 0's, unused otherwise).
fn pong_topic() -> timeless_msgs::Topic<Observation> {
    keys().robot(0).obs()
}

/// Echoes every observation: the smallest machine, so the figure is the shell's own cost.
struct Echo;

impl Machine for Echo {
    type In = Observation;
    type Out = Observation;
    fn handle(&mut self, _now: f64, event: Event<Observation>, out: &mut Vec<Observation>) {
        if let Event::Input(obs) = event {
            out.push(obs);
        }
    }
}

fn pong(path: PongPath, mode: Mode, connect: &str) -> Result<()> {
    let config = match mode {
        Mode::Peer => SessionConfig::peer(&[], &[connect]),
        _ => SessionConfig::client(connect),
    };
    match path {
        PongPath::Raw => {
            let session = config.open()?;
            let publisher = session
                .declare_publisher(pong_topic().key().to_string())
                .express(true)
                .wait()
                .map_err(|e| anyhow!("{e}"))?;
            let _sub = session
                .declare_subscriber(keys().obs().key().to_string())
                .callback(move |sample| {
                    let _ = publisher.put(sample.payload().clone()).wait();
                })
                .wait()
                .map_err(|e| anyhow!("{e}"))?;
            // Until the bench kills it.
            loop {
                std::thread::sleep(Duration::from_secs(3600));
            }
        }
        PongPath::Stack | PongPath::Inline => {
            let args = CommonArgs {
                connect: config.connect.clone(),
                listen: vec![],
                mode,
                zenoh_config: None,
                ns: NS.into(),
                robot: None,
                clock: if path == PongPath::Inline { Clock::Sim } else { Clock::Wall },
                nice: None,
                rt_priority: None,
            };
            let mut shell = Shell::open("pong", &args)?;
            shell.deliver_inline();
            shell.subscribe(&keys().obs(), |o| o)?;
            let out = shell.publisher(&pong_topic(), Lane::Control)?;
            shell.run_owned(Echo, move |obs, io| {
                io.publish(out, &obs);
                Ok(())
            })?;
            Ok(())
        }
    }
}

/// The message of the latency measurement: an observation of a 64-dim state, as the nodes send it.
fn observation() -> Observation {
    Observation {
        header: Header::new(0, 0.0),
        episode: 0,
        attempt: 0,
        t_capture: 0.0,
        x: (0..64).map(|i| i as f64 * 0.1).collect(),
        u_applied: vec![0.0; 8],
        xdot: vec![0.0; 64],
        t_delivered: 0.0,
    }
}

/// The pong process on `path`, connected to `endpoint` (killed by the caller).
fn start_pong(path: PongPath, mode: Mode, endpoint: &str) -> Result<std::process::Child> {
    let mode_name = if mode == Mode::Peer { "peer" } else { "client" };
    let path_name = match path {
        PongPath::Raw => "raw",
        PongPath::Stack => "stack",
        PongPath::Inline => "inline",
    };
    Command::new(std::env::current_exe()?)
        .args(["pong", "--path", path_name, "--mode", mode_name, "--connect", endpoint])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .context("starting the pong process")
}

/// Sends `payload` until the pong answers (its subscription has propagated), up to 20 s.
fn warm_up<T>(publisher: &zenoh::pubsub::Publisher<'_>, rx: &flume::Receiver<T>, payload: &[u8]) -> Result<()> {
    let warm = Instant::now();
    loop {
        publisher.put(payload.to_vec()).wait().map_err(|e| anyhow!("{e}"))?;
        if rx.recv_timeout(Duration::from_millis(20)).is_ok() {
            return Ok(());
        }
        if warm.elapsed() > Duration::from_secs(20) {
            bail!("the pong process never answered");
        }
    }
}

/// One-way latency (µs) p50 and p99 of `messages` ping-pongs with a pong process on `path`.
fn latency(messages: usize, mode: Mode, path: PongPath) -> Result<(f64, f64)> {
    let port = timeless_node::free_port()?;
    let endpoint = format!("tcp/127.0.0.1:{port}");
    // The ping side hosts the router (client mode) or listens as a peer.
    let (_router, session) = match mode {
        Mode::Peer => (None, SessionConfig::peer(&[&endpoint], &[]).open()?),
        _ => {
            let router = SessionConfig::router(&endpoint).open()?;
            (Some(router), SessionConfig::client(&endpoint).open()?)
        }
    };
    let mut child = start_pong(path, mode, &endpoint)?;
    let result = (|| {
        let publisher = session
            .declare_publisher(keys().obs().key().to_string())
            .express(true)
            .wait()
            .map_err(|e| anyhow!("{e}"))?;
        let (tx, rx) = flume::unbounded::<Instant>();
        let _sub = session
            .declare_subscriber(pong_topic().key().to_string())
            .callback(move |_| {
                let _ = tx.send(Instant::now());
            })
            .wait()
            .map_err(|e| anyhow!("{e}"))?;
        let bytes = encode(&observation());
        warm_up(&publisher, &rx, &bytes)?;
        for _ in 0..200 {
            publisher.put(bytes.clone()).wait().map_err(|e| anyhow!("{e}"))?;
            let _ = rx.recv_timeout(Duration::from_secs(1));
        }
        while rx.try_recv().is_ok() {}
        let mut one_way = Vec::with_capacity(messages);
        for _ in 0..messages {
            let sent = Instant::now();
            publisher.put(bytes.clone()).wait().map_err(|e| anyhow!("{e}"))?;
            let back = rx.recv_timeout(Duration::from_secs(1)).map_err(|_| anyhow!("a pong was lost"))?;
            one_way.push((back - sent).as_secs_f64() * 1e6 / 2.0);
            // One round trip at a time, 1 ms apart: latency, not throughput.
            std::thread::sleep(Duration::from_micros(500));
        }
        one_way.sort_by(f64::total_cmp);
        Ok((timeless_core::stats::percentile(&one_way, 0.5), timeless_core::stats::percentile(&one_way, 0.99)))
    })();
    let _ = child.kill();
    let _ = child.wait();
    result
}

fn launch(dir: &Path, spec: &LaunchSpec) -> Result<(String, PathBuf)> {
    let file = dir.join(format!("{}.toml", spec.name));
    spec.write(&file)?;
    let bin = std::env::current_exe()?.parent().ok_or_else(|| anyhow!("no exe folder"))?.join("timeless-launch");
    let runs = dir.join(format!("runs-{}", spec.name));
    let out = Command::new(bin).arg(&file).arg("--runs-dir").arg(&runs).output().context("running timeless-launch")?;
    let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    if !out.status.success() {
        bail!("timeless-launch failed:\n{text}");
    }
    Ok((text, runs.join("latest")))
}

/// The benchmark's stack, with the knobs the README recommends (peer links, real-time
/// priority on the control path) unless `plain`.
fn stack_spec(name: &str, clock: Clock, dt: f64, n: i64, m: i64, episodes: i64, plain: bool) -> LaunchSpec {
    let mut spec = LaunchSpec::new(name, clock).with_viz(false);
    if !plain {
        for node in ["plant", "perception", "controller"] {
            spec = spec.set(node, "rt_priority", 10);
        }
        spec = spec.set("learner", "nice", 10);
    }
    spec.dt(dt)
        .set("plant", "n", n)
        .set("plant", "m", m)
        .set("perception", "err", 2.0)
        .set("learner", "episodes", episodes)
        .set("learner", "policy_steps", 10)
}

/// Steps of a sim-time run and their rate: delivered observations over collection seconds.
fn steps_per_second(run: &Path) -> Result<(f64, f64)> {
    let csv = std::fs::read_to_string(run.join("eval.csv"))?;
    let (mut steps, mut seconds) = (0.0, 0.0);
    for line in csv.lines().skip(1) {
        let f: Vec<f64> = line.split(',').map(|v| v.parse().unwrap_or(0.0)).collect();
        steps += f[5];
        seconds += f[9];
    }
    Ok((steps, steps / seconds))
}

/// A node's shell counter `key` (`work_us`: its time in events and their outputs; `ahead_us`:
/// its work ahead, after them) from its log's last line, in seconds.
fn shell_seconds(run: &Path, node: &str, key: &str) -> Result<f64> {
    let log = std::fs::read_to_string(run.join(format!("{node}.log"))).with_context(|| format!("{node}.log"))?;
    let line =
        log.lines().rev().find(|l| l.contains("shutting down")).ok_or_else(|| anyhow!("{node}: no exit line"))?;
    Ok(field(line, key).parse::<f64>().with_context(|| format!("{node}: {key}"))? * 1e-6)
}

/// Seconds the learner spent training (its phases, from results.json): not per-message work.
fn training_seconds(run: &Path) -> Result<f64> {
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(run.join("results.json"))?)?;
    let episodes = json["runs"][0]["episodes"].as_array().ok_or_else(|| anyhow!("results.json: no episodes"))?;
    let phase = |e: &serde_json::Value, k: &str| e["phases"][k].as_f64().unwrap_or(0.0);
    Ok(episodes
        .iter()
        .map(|e| ["prepare", "fit", "policy", "selection"].iter().map(|k| phase(e, k)).sum::<f64>())
        .sum())
}

/// The floor's sends: a sequence number, padded to the size of the stack's observation.
fn numbered(seq: u64, size: usize) -> Vec<u8> {
    let mut bytes = seq.to_le_bytes().to_vec();
    bytes.resize(size.max(8), 0);
    bytes
}

/// Raw Zenoh at 1 kHz for `seconds`: each message's round trip through a raw pong (two hops,
/// as a command's perception → controller → plant), sent on an absolute 1 ms schedule. Prints
/// one `floor` line in the plant's `command delay` format (lost messages count as late).
fn floor(seconds: u64, rt_priority: Option<i32>) -> Result<()> {
    // Before Zenoh starts its threads and the pong process starts: both inherit it. Without the
    // privilege the floor runs at default priority, as the stack's nodes then do, and says so.
    let fifo = match rt_priority.map(timeless_node::scheduling::set_realtime) {
        Some(Ok(())) => "yes",
        Some(Err(e)) => {
            eprintln!("stack-bench floor: no SCHED_FIFO ({e}); measuring at default priority");
            "no"
        }
        None => "no",
    };
    let endpoint = format!("tcp/127.0.0.1:{}", timeless_node::free_port()?);
    let session = SessionConfig::peer(&[&endpoint], &[]).open()?;
    let mut child = start_pong(PongPath::Raw, Mode::Peer, &endpoint)?;
    let result = (|| {
        let publisher = session
            .declare_publisher(keys().obs().key().to_string())
            .express(true)
            .wait()
            .map_err(|e| anyhow!("{e}"))?;
        let (tx, rx) = flume::unbounded::<(u64, Instant)>();
        let _sub = session
            .declare_subscriber(pong_topic().key().to_string())
            .callback(move |sample| {
                let bytes = sample.payload().to_bytes();
                if let Some(seq) = bytes.get(..8).and_then(|b| b.try_into().ok()).map(u64::from_le_bytes) {
                    let _ = tx.send((seq, Instant::now()));
                }
            })
            .wait()
            .map_err(|e| anyhow!("{e}"))?;
        let size = encode(&observation()).len();
        warm_up(&publisher, &rx, &numbered(u64::MAX, size))?;
        while rx.try_recv().is_ok() {}
        let count = (seconds * 1000) as usize;
        let mut sent = vec![None; count];
        let start = Instant::now() + Duration::from_millis(10);
        for (k, slot) in sent.iter_mut().enumerate() {
            let due = start + Duration::from_millis(k as u64);
            std::thread::sleep(due.saturating_duration_since(Instant::now()));
            *slot = Some(Instant::now());
            publisher.put(numbered(k as u64, size)).wait().map_err(|e| anyhow!("{e}"))?;
        }
        // Every reply, or what came until 200 ms passed without one (the rest count as lost).
        let mut delays = vec![f64::INFINITY; count];
        let mut answered = 0;
        while answered < count {
            let Ok((seq, at)) = rx.recv_timeout(Duration::from_millis(200)) else { break };
            if let Some(Some(t)) = sent.get(seq as usize) {
                delays[seq as usize] = (at - *t).as_secs_f64();
                answered += 1;
            }
        }
        let lost = delays.iter().filter(|d| d.is_infinite()).count();
        delays.sort_by(f64::total_cmp);
        let q = |p: f64| timeless_core::stats::percentile(&delays, p) * 1e3;
        let late = delays.iter().filter(|&&d| d > 1e-3).count();
        println!(
            "floor n={count} p50={:.3}ms p99={:.3}ms max={:.3}ms late(>1ms)={late} lost={lost} fifo={fifo}",
            q(0.5),
            q(0.99),
            q(1.0)
        );
        Ok(())
    })();
    let _ = child.kill();
    let _ = child.wait();
    result
}

/// Runs the floor in a process of its own (its priority must not reach the launcher's nodes).
fn run_floor(seconds: u64, rt_priority: Option<i32>) -> Result<String> {
    let mut cmd = Command::new(std::env::current_exe()?);
    cmd.args(["floor", "--seconds", &seconds.to_string()]);
    if let Some(p) = rt_priority {
        cmd.args(["--rt-priority", &p.to_string()]);
    }
    let out = cmd.output().context("running the floor")?;
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    if !out.status.success() {
        bail!("the floor failed: {text}{}", String::from_utf8_lossy(&out.stderr));
    }
    text.lines().find(|l| l.starts_with("floor ")).map(str::to_string).ok_or_else(|| anyhow!("no floor line: {text}"))
}

/// A value of a `key=value` line (the plant's `command delay` and the floor's).
fn field(line: &str, key: &str) -> String {
    line.split(&format!("{key}=")).nth(1).and_then(|v| v.split_whitespace().next()).unwrap_or("?").to_string()
}

/// Late commands as a share (%) of a delay line's n.
fn late_share(line: &str) -> f64 {
    field(line, "late(>1ms)").parse::<f64>().unwrap_or(f64::NAN) / field(line, "n").parse::<f64>().unwrap_or(f64::NAN)
        * 100.0
}

/// The plant's command-delay line of a 1 kHz stack run.
fn khz_run(dir: &Path, name: &str, seconds: u64, links: Links, plain: bool, viz: bool) -> Result<String> {
    let mut spec =
        stack_spec(name, Clock::Wall, 0.001, 64, 8, seconds as i64, plain).set("perception", "err", 1.0).with_viz(viz);
    spec.links = links;
    let (out, _) = launch(dir, &spec)?;
    out.lines()
        .find(|l| l.contains("command delay"))
        .map(str::to_string)
        .ok_or_else(|| anyhow!("no delay line:\n{out}"))
}

/// Sim time, (8, 8): the stack's control steps per second against three raw hops measured just
/// before each run, and where a step goes, node by node.
fn sim_time(dir: &Path, sim_episodes: u64, runs: usize, messages: usize) -> Result<()> {
    println!("\n## Sim time, (8, 8), {sim_episodes} episodes a run: control steps per second (3 messages per step), each run right after its ceiling: three raw hops, ping-pong of {messages} round trips\n");
    println!("| links | run | stack steps/s | raw hop p50 µs | ceiling of 3 raw hops (1 / 3·p50) | ratio |");
    println!("|---|---|---|---|---|---|");
    let episodes = sim_episodes as i64;
    let mut split = Vec::new();
    let mut ratios: Vec<(&str, f64)> = Vec::new();
    for run in 1..=runs {
        for (name, links, mode) in [("router", Links::Router, Mode::Client), ("peer", Links::Peer, Mode::Peer)] {
            let (p50, _) = latency(messages, mode, PongPath::Raw)?;
            let mut spec = stack_spec(&format!("sim-{name}-{run}"), Clock::Sim, 0.01, 8, 8, episodes, false);
            spec.links = links;
            let (_, dir) = launch(dir, &spec)?;
            let (steps, rate) = steps_per_second(&dir)?;
            let ceiling = 1e6 / (3.0 * p50);
            println!("| {name} | {run} | {rate:.0} | {p50:.1} | {ceiling:.0} | {:.2} |", rate / ceiling);
            ratios.push((name, rate / ceiling));
            let per_step = |seconds: f64| seconds / steps * 1e6;
            let mut nodes = Vec::new();
            for node in ["plant", "perception", "controller"] {
                nodes.push(per_step(shell_seconds(&dir, node, "work_us")?));
            }
            nodes.push(per_step(shell_seconds(&dir, "learner", "work_us")? - training_seconds(&dir)?));
            nodes.push(per_step(shell_seconds(&dir, "plant", "ahead_us")?));
            split.push((name, run, 1e6 / rate, 3.0 * p50, nodes));
        }
    }
    for name in ["router", "peer"] {
        let mine: Vec<f64> = ratios.iter().filter(|(n, _)| *n == name).map(|(_, r)| *r).collect();
        let met = mine.iter().filter(|r| **r >= 0.8).count();
        println!("{name}: ratio ≥ 0.8 in {met} of {} runs", mine.len());
    }
    println!("\n### Where a sim-time control step goes (µs per step; each node's own time from its shell's `work_us`: the control path's three in series with the hops, the learner's copies, without its training, on the other core beside them; the plant's work ahead, the next round's exact steps made while the observation travels, from `ahead_us`)\n");
    println!("| links | run | step | 3 raw hops | plant | perception | controller | rest | learner (beside) | plant ahead (beside) |");
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for (name, run, step, hops, nodes) in split {
        let rest = step - hops - nodes[..3].iter().sum::<f64>();
        let cells: Vec<String> = nodes[..3].iter().map(|v| format!("{v:.1}")).collect();
        println!(
            "| {name} | {run} | {step:.1} | {hops:.1} | {} | {rest:.1} | {:.1} | {:.1} |",
            cells.join(" | "),
            nodes[3],
            nodes[4]
        );
    }
    Ok(())
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    match cli.role {
        Some(Role::Pong { path, mode, connect }) => return pong(path, mode, &connect),
        Some(Role::Floor { seconds, rt_priority }) => return floor(seconds, rt_priority),
        None => {}
    }
    println!(
        "## Hop latency, one-way (RTT/2), ping-pong between two processes, 64-dim observation (CBOR, {} B), {} round trips\n",
        encode(&observation()).len(),
        cli.messages
    );
    println!("(stack: the shell in wall clock, the machine on its own thread; sim time's inline: on the thread that received the message, as plant, perception and controller run in sim time)\n");
    println!("| path | stack | raw p50 µs | raw p99 µs | stack p50 µs | stack p99 µs | p50 ratio | p99 ratio |");
    println!("|---|---|---|---|---|---|---|---|");
    for (name, mode) in [("client → router → client", Mode::Client), ("peer → peer", Mode::Peer)] {
        let (r50, r99) = latency(cli.messages, mode, PongPath::Raw)?;
        for (shell, path) in [("wall clock", PongPath::Stack), ("sim time, inline", PongPath::Inline)] {
            let (s50, s99) = latency(cli.messages, mode, path)?;
            let ratios = (s50 / r50, s99 / r99);
            println!(
                "| {name} | {shell} | {r50:.1} | {r99:.1} | {s50:.1} | {s99:.1} | {:.2} | {:.2} |",
                ratios.0, ratios.1
            );
        }
    }
    let dir = std::env::temp_dir().join(format!("stack-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    if cli.sim_episodes > 0 && cli.sim_runs > 0 {
        sim_time(&dir, cli.sim_episodes, cli.sim_runs, cli.messages)?;
    }
    if cli.seconds > 0 {
        println!("\n## Wall clock at 1 kHz, (64, 8), {} s of control: delivery-to-application delay\n", cli.seconds);
        println!("| knobs | commands | p50 ms | p99 ms | max ms | late (> 1 ms) |");
        println!("|---|---|---|---|---|---|");
        let knobs = [
            ("router links, default priority", Links::Router, true, false),
            ("peer links, default priority", Links::Peer, true, false),
            ("peer links, SCHED_FIFO control path, learner at nice 10", Links::Peer, false, false),
            ("the same with viz recording an .rrd (the launch files' default)", Links::Peer, false, true),
        ];
        for (i, (name, links, plain, viz)) in knobs.into_iter().enumerate() {
            let line = khz_run(&dir, &format!("khz{i}"), cli.seconds, links, plain, viz)?;
            let ms = |key| field(&line, key).trim_end_matches("ms").to_string();
            println!(
                "| {name} | {} | {} | {} | {} | {} ({:.2} %) |",
                field(&line, "n"),
                ms("p50"),
                ms("p99"),
                ms("max"),
                field(&line, "late(>1ms)"),
                late_share(&line)
            );
        }
    }
    if cli.seconds > 0 && cli.khz_runs > 0 {
        println!(
            "\n## 1 kHz, (64, 8), the launch files' knobs (peer links, SCHED_FIFO 10 control path, learner at nice 10, viz recording), {} consecutive runs, each beside raw Zenoh's floor: two raw hops at 1 kHz, SCHED_FIFO 10, measured just before it\n",
            cli.khz_runs
        );
        println!("| run | raw late (> 1 ms) | raw p99 ms | raw at SCHED_FIFO | stack late (> 1 ms) | stack p99 ms | stack / raw late |");
        println!("|---|---|---|---|---|---|---|");
        for run in 0..cli.khz_runs {
            let raw = run_floor(cli.seconds, Some(10))?;
            let stack = khz_run(&dir, &format!("khz-run{run}"), cli.seconds, Links::Peer, false, true)?;
            let (r, s) = (late_share(&raw), late_share(&stack));
            let p99 = |l: &str| field(l, "p99").trim_end_matches("ms").to_string();
            let ratio =
                if r > 0.0 { format!("{:.2}", s / r) } else { format!("– (raw: none late of {})", field(&raw, "n")) };
            println!(
                "| {run} | {r:.2} % | {} | {} | {s:.2} % | {} | {ratio} |",
                p99(&raw),
                field(&raw, "fifo"),
                p99(&stack)
            );
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}
