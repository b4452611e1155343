//! The ping-pong of a latency measurement: raw Zenoh or the stack's shell on the pong side,
//! both sides in processes of their own so that each measurement runs on the Zenoh runtime
//! it names (Zenoh reads its runtime parameters once per process).

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context, Result};
use clap::ValueEnum;
use timeless_msgs::{encode, Header, Observation};
use timeless_node::{Clock, CommonArgs, Event, Lane, Machine, Mode, SessionConfig, Shell};
use zenoh::Wait;

use crate::key_values::field;

/// What answers the pings.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum PongPath {
    /// A Zenoh callback republishing the bytes.
    Raw,
    /// The node shell with a one-state machine (wall clock: the machine on its own thread).
    Stack,
    /// The same in sim time, as plant, perception and controller run it: the machine on the
    /// Zenoh thread that received the message (inline delivery).
    Inline,
}

impl PongPath {
    /// Its value on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Raw => "raw",
            Self::Stack => "stack",
            Self::Inline => "inline",
        }
    }
}

/// The namespace of the latency measurements.
pub const NS: &str = "bench";

/// Keys of the latency measurements' namespace.
pub fn keys() -> timeless_msgs::Keys {
    timeless_msgs::Keys::new(NS).expect("valid")
}

/// Where the pong side answers: an observation topic of its own (robot 0's, unused otherwise).
pub fn pong_topic() -> timeless_msgs::Topic<Observation> {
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

/// The pong side: echoes every observation on `path`, connected to `connect`, until killed.
pub fn pong(path: PongPath, mode: Mode, connect: &str) -> Result<()> {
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
pub fn observation() -> Observation {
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
pub fn start_pong(path: PongPath, mode: Mode, endpoint: &str) -> Result<std::process::Child> {
    Command::new(std::env::current_exe()?)
        .args(["pong", "--path", path.name(), "--mode", mode.name(), "--connect", endpoint])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .context("starting the pong process")
}

/// Sends `payload` until the pong answers (its subscription has propagated), up to 20 s.
pub fn warm_up<T>(publisher: &zenoh::pubsub::Publisher<'_>, rx: &flume::Receiver<T>, payload: &[u8]) -> Result<()> {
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

/// The ping side, in a process of its own: `messages` ping-pongs with a pong process on
/// `path`; prints one `ping p50=… p99=…` line (one-way µs, RTT/2).
pub fn ping(messages: usize, mode: Mode, path: PongPath) -> Result<()> {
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
    let result = round_trips(&session, messages);
    let _ = child.kill();
    let _ = child.wait();
    let (p50, p99) = result?;
    println!("ping p50={p50:.3} p99={p99:.3}");
    Ok(())
}

/// One-way latency (µs) p50 and p99 of `messages` round trips, one at a time, 0.5 ms apart.
fn round_trips(session: &zenoh::Session, messages: usize) -> Result<(f64, f64)> {
    let publisher =
        session.declare_publisher(keys().obs().key().to_string()).express(true).wait().map_err(|e| anyhow!("{e}"))?;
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
        // One round trip at a time, 0.5 ms apart: latency, not throughput.
        std::thread::sleep(Duration::from_micros(500));
    }
    one_way.sort_by(f64::total_cmp);
    Ok((timeless_core::stats::percentile(&one_way, 0.5), timeless_core::stats::percentile(&one_way, 0.99)))
}

/// One-way latency (µs) p50 and p99 of `messages` ping-pongs with a pong on `path`, both
/// processes on the Zenoh runtime `runtime` (a `ZENOH_RUNTIME` value).
pub fn latency(messages: usize, mode: Mode, path: PongPath, runtime: &str) -> Result<(f64, f64)> {
    let out = Command::new(std::env::current_exe()?)
        .args(["ping", "--path", path.name(), "--mode", mode.name(), "--messages", &messages.to_string()])
        .env(timeless_node::runtime::ZENOH_RUNTIME, runtime)
        .stderr(Stdio::inherit())
        .output()
        .context("running the ping process")?;
    let text = String::from_utf8_lossy(&out.stdout);
    if !out.status.success() {
        bail!("the ping process failed: {text}");
    }
    let line = text.lines().find(|l| l.starts_with("ping ")).ok_or_else(|| anyhow!("no ping line: {text}"))?;
    let value = |key: &str| field(line, key).parse::<f64>().map_err(|_| anyhow!("no {key} in `{line}`"));
    Ok((value("p50")?, value("p99")?))
}
