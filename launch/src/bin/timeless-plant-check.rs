//! `timeless-plant-check -- <plant command …>`: runs any plant command against the plant contract
//! (docs/plant-contract.md) from outside, as the stack would, and prints PASS/FAIL per duty.
//! Exit 0 when every check passes, 1 when one fails, 2 for bad usage.

use std::process::{Child, Command, ExitCode, Stdio};
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context, Result};
use clap::Parser;
use timeless_msgs::{
    decode, encode, ClockMode, Command as Cmd, Due, EpisodeEvent, EpisodeKind, EpisodeRequest, Eval, Header, Heartbeat,
    Keys, PlantSpec, PlantState, PolicyKind, PolicyMsg, Schedule, X0Distribution,
};
use timeless_node::SessionConfig;
use zenoh::Wait;

/// Checks a plant command against the plant contract.
#[derive(Debug, Parser)]
#[command(
    name = "timeless-plant-check",
    version,
    about = "Checks any plant command against the plant contract (docs/plant-contract.md): PASS/FAIL per duty"
)]
struct Cli {
    /// Seconds to wait for each eval (a plant evaluating by rollouts may take a while).
    #[arg(long, default_value_t = 60.0)]
    eval_timeout: f64,
    /// Seconds to wait for the plant to answer its spec after it starts.
    #[arg(long, default_value_t = 60.0)]
    spec_timeout: f64,
    /// The plant command and its own arguments (after `--`); the checker adds --connect, --mode,
    /// --ns and --clock.
    #[arg(required = true, last = true)]
    command: Vec<String>,
}

/// A plant started by the checker, killed when dropped.
struct Plant(Child);

impl Drop for Plant {
    fn drop(&mut self) {
        // SAFETY: signalling a child we started.
        unsafe { libc::kill(self.0.id() as i32, libc::SIGTERM) };
        let deadline = Instant::now() + Duration::from_secs(2);
        while Instant::now() < deadline {
            if matches!(self.0.try_wait(), Ok(Some(_))) {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

struct Checker {
    session: zenoh::Session,
    keys: Keys,
    seq: u64,
}

fn zerr(e: impl std::fmt::Display) -> anyhow::Error {
    anyhow!("{e}")
}

impl Checker {
    fn header(&mut self) -> Header {
        self.seq += 1;
        Header::new(self.seq, 0.0)
    }

    fn put<T: serde::Serialize>(&self, key: &str, msg: &T) -> Result<()> {
        self.session.put(key, encode(msg)).wait().map_err(zerr)
    }

    fn spec(&mut self, patience: Duration) -> Result<PlantSpec> {
        let req = EpisodeRequest { header: self.header(), episode: 0 };
        let deadline = Instant::now() + patience;
        loop {
            let replies = self
                .session
                .get(self.keys.spec())
                .payload(encode(&req))
                .timeout(Duration::from_millis(500))
                .wait()
                .map_err(zerr)?;
            while let Ok(reply) = replies.recv() {
                if let Ok(sample) = reply.result() {
                    return decode::<PlantSpec>(&sample.payload().to_bytes())
                        .map_err(|e| anyhow!("the reply does not decode as a PlantSpec: {e}"));
                }
            }
            if Instant::now() > deadline {
                bail!("no reply on {} within {patience:?}", self.keys.spec());
            }
        }
    }

    fn start(&mut self, episode: u64, attempt: u64) -> Result<()> {
        let ev = EpisodeEvent {
            header: self.header(),
            episode,
            attempt,
            kind: EpisodeKind::Start,
            policy_version: episode,
            samples: 0,
        };
        self.put(&self.keys.episode(), &ev)
    }
}

fn states(rx: &flume::Receiver<zenoh::sample::Sample>, timeout: Duration) -> Option<PlantState> {
    let deadline = Instant::now() + timeout;
    while let Some(left) = deadline.checked_duration_since(Instant::now()) {
        let sample = rx.recv_timeout(left).ok()?;
        if let Ok(s) = decode::<PlantState>(&sample.payload().to_bytes()) {
            return Some(s);
        }
    }
    None
}

fn inside_x0(spec: &PlantSpec, x: &[f64]) -> bool {
    match &spec.x0 {
        X0Distribution::Uniform { low, high } => x.iter().zip(low.iter().zip(high)).all(|(v, (l, h))| l <= v && v <= h),
        X0Distribution::Normal { mean, std } => {
            x.iter().zip(mean.iter().zip(std)).all(|(v, (m, s))| (v - m).abs() <= 6.0 * s + 1e-12)
        }
    }
}

fn launch(command: &[String], endpoint: &str, ns: &str, clock: &str) -> Result<Plant> {
    let child = Command::new(&command[0])
        .args(&command[1..])
        .arg(format!("--connect={endpoint}"))
        .arg("--mode=client")
        .arg(format!("--ns={ns}"))
        .arg(format!("--clock={clock}"))
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .with_context(|| format!("starting {}", command[0]))?;
    Ok(Plant(child))
}

/// One named check's outcome.
fn report(name: &str, result: Result<String>, failures: &mut u32) {
    match result {
        Ok(detail) => println!("PASS  {name}: {detail}"),
        Err(e) => {
            *failures += 1;
            println!("FAIL  {name}: {e:#}");
        }
    }
}

fn sim_time_checks(cli: &Cli, endpoint: &str, failures: &mut u32) -> Result<()> {
    let ns = format!("check-sim-{}", std::process::id());
    let keys = Keys::new(&ns).map_err(zerr)?;
    let session = SessionConfig::client(endpoint).open()?;
    let alive = session
        .liveliness()
        .declare_subscriber(keys.alive("plant"))
        .history(true)
        .with(flume::unbounded())
        .wait()
        .map_err(zerr)?;
    let beats = session.declare_subscriber(keys.heartbeat("plant")).with(flume::unbounded()).wait().map_err(zerr)?;
    let state_rx = session.declare_subscriber(keys.plant_state()).with(flume::unbounded()).wait().map_err(zerr)?;
    let eval_rx = session.declare_subscriber(keys.eval()).with(flume::unbounded()).wait().map_err(zerr)?;
    let _plant = launch(&cli.command, endpoint, &ns, "sim")?;
    let mut c = Checker { session, keys: keys.clone(), seq: 0 };

    let spec = c.spec(Duration::from_secs_f64(cli.spec_timeout));
    report(
        "spec answered and well-formed",
        spec.as_ref().map_err(|e| anyhow!("{e:#}")).and_then(|s| {
            timeless_node::wire::task_from_spec(s).map_err(|e| anyhow!("{e}"))?;
            if s.mode != ClockMode::SimTime {
                bail!("mode is {:?} under --clock=sim", s.mode);
            }
            Ok(format!("{} (n, m) = ({}, {}), T = {}, dt = {}", s.simulator, s.n, s.m, s.horizon, s.dt))
        }),
        failures,
    );
    let spec = spec?;
    report(
        "liveliness token alive/plant",
        alive.recv_timeout(Duration::from_secs(10)).map(|_| "declared".into()).map_err(|_| anyhow!("none in 10 s")),
        failures,
    );
    report(
        "heartbeat at about 10 Hz",
        (|| {
            let t0 = Instant::now();
            let mut n = 0;
            while t0.elapsed() < Duration::from_secs(1) {
                if let Ok(s) = beats.recv_timeout(Duration::from_millis(300)) {
                    let hb = decode::<Heartbeat>(&s.payload().to_bytes()).map_err(|e| anyhow!("{e}"))?;
                    if hb.node != "plant" {
                        bail!("heartbeat names node `{}`", hb.node);
                    }
                    n += 1;
                } else {
                    bail!("silent for 300 ms");
                }
            }
            if n < 7 {
                bail!("{n} heartbeats in 1 s");
            }
            Ok(format!("{n} in 1 s"))
        })(),
        failures,
    );

    // Lockstep: three due samples; the plant publishes sample k, then waits for its command.
    let dt = spec.dt;
    let due: Vec<Due> =
        (0..3).map(|k| Due { index: k, sample_at: k as f64 * dt, deliver_at: k as f64 * dt + 0.25 * dt }).collect();
    let episode_run = |c: &mut Checker, attempt: u64| -> Result<(Vec<PlantState>, bool)> {
        c.start(0, attempt)?;
        let schedule = Schedule { header: c.header(), episode: 0, attempt, due: due.clone() };
        c.put(&c.keys.schedule(), &schedule)?;
        let mut got = Vec::new();
        let mut waited = true;
        for d in &due {
            let s = states(&*state_rx, Duration::from_secs(10)).ok_or_else(|| anyhow!("no sample {}", d.index))?;
            if s.index != Some(d.index) || (s.t - d.sample_at).abs() > 1e-9 || s.attempt != attempt {
                bail!(
                    "expected sample {} at t = {}, got {:?} at t = {} (attempt {})",
                    d.index,
                    d.sample_at,
                    s.index,
                    s.t,
                    s.attempt
                );
            }
            // Nothing may come before the command for this sample.
            if states(&*state_rx, Duration::from_millis(200)).is_some() {
                waited = false;
            }
            let cmd = Cmd {
                header: c.header(),
                episode: 0,
                attempt,
                obs_seq: Some(d.index),
                t: d.deliver_at,
                u: vec![0.1; spec.m],
                policy_version: 0,
            };
            c.put(&c.keys.cmd(), &cmd)?;
            got.push(s);
        }
        let last = states(&*state_rx, Duration::from_secs(10)).ok_or_else(|| anyhow!("no final state"))?;
        if last.index.is_some() || (last.t - spec.horizon).abs() > 1e-9 {
            bail!("the final state is {:?} at t = {} (expected none at T = {})", last.index, last.t, spec.horizon);
        }
        got.push(last);
        Ok((got, waited))
    };
    let first = episode_run(&mut c, 1);
    report(
        "sim-time lockstep",
        first.as_ref().map_err(|e| anyhow!("{e:#}")).and_then(|(s, waited)| {
            if !waited {
                bail!("a sample came before the command for the previous one");
            }
            if s.iter().any(|s| s.x.len() != spec.n || s.u.len() != spec.m || s.xdot.len() != spec.n) {
                bail!("a state has the wrong dimensions");
            }
            Ok("each sample at its sample_at, the next only after its command, the final state at T".into())
        }),
        failures,
    );
    let second = episode_run(&mut c, 2);
    report(
        "reset honoured",
        (|| {
            let (a, b) = (&first.as_ref().map_err(|e| anyhow!("{e:#}"))?.0, &second?.0);
            if !inside_x0(&spec, &a[0].x) {
                bail!("x0 = {:?} is outside the declared distribution", a[0].x);
            }
            if a[0].u.iter().any(|u| *u != 0.0) {
                bail!("u = {:?} at the start (must be 0)", a[0].u);
            }
            if a[0].x != b[0].x {
                bail!("a retried attempt starts from {:?}, the first from {:?}", b[0].x, a[0].x);
            }
            if a[1].u.iter().all(|u| *u == 0.0) {
                bail!("the command was not applied: u = {:?} at sample 1", a[1].u);
            }
            Ok(format!("x0 = {:?} in the declared distribution, again on a retried attempt", a[0].x))
        })(),
        failures,
    );

    // Eval: a zero linear policy, version 1 (this run's next).
    let policy = PolicyMsg {
        header: c.header(),
        version: 1,
        kind: PolicyKind::Linear { n: spec.n, m: spec.m, bias: false },
        params: vec![0.0; spec.n * spec.m],
        exploration_std: 0.0,
        model: None,
    };
    c.put(&c.keys.policy(), &policy)?;
    report(
        "eval published",
        (|| {
            let deadline = Instant::now() + Duration::from_secs_f64(cli.eval_timeout);
            while let Some(left) = deadline.checked_duration_since(Instant::now()) {
                let s = eval_rx.recv_timeout(left).map_err(|_| anyhow!("no eval within {} s", cli.eval_timeout))?;
                let e =
                    decode::<Eval>(&s.payload().to_bytes()).map_err(|e| anyhow!("the eval does not decode: {e}"))?;
                if e.policy_version == 1 {
                    if !(e.eval_cost >= 0.0) {
                        bail!("eval_cost = {}", e.eval_cost);
                    }
                    return Ok(format!("eval_cost {:.4}, reference {:?}", e.eval_cost, e.reference_cost));
                }
            }
            bail!("no eval within {} s", cli.eval_timeout)
        })(),
        failures,
    );

    // Malformed: garbage on every subscribed topic and the queryable; the plant lives on,
    // counts them, and still answers its spec.
    let garbage: [&[u8]; 4] = [b"\xff\x00garbage", b"", &encode(&"a string")[..], &encode(&42u8)[..]];
    for g in garbage {
        for key in [c.keys.episode(), c.keys.schedule(), c.keys.cmd(), c.keys.policy()] {
            c.session.put(key, g.to_vec()).wait().map_err(zerr)?;
        }
        let _ = c.session.get(c.keys.spec()).payload(g.to_vec()).timeout(Duration::from_millis(200)).wait();
    }
    report(
        "malformed requests rejected",
        (|| {
            std::thread::sleep(Duration::from_millis(300)); // let the garbage be handled: no event to wait on
            let deadline = Instant::now() + Duration::from_secs(3);
            let mut malformed = 0;
            while Instant::now() < deadline {
                if let Ok(s) = beats.recv_timeout(Duration::from_millis(500)) {
                    if let Ok(hb) = decode::<Heartbeat>(&s.payload().to_bytes()) {
                        malformed = hb.malformed;
                        if malformed > 0 {
                            break;
                        }
                    }
                } else {
                    bail!("the heartbeat stopped after malformed input (did the plant die?)");
                }
            }
            if malformed == 0 {
                bail!("the heartbeat counts no malformed message");
            }
            c.spec(Duration::from_secs(5))?;
            Ok(format!("alive, counted {malformed} malformed, still answers its spec"))
        })(),
        failures,
    );
    Ok(())
}

fn wall_clock_checks(cli: &Cli, endpoint: &str, failures: &mut u32) -> Result<()> {
    let ns = format!("check-wall-{}", std::process::id());
    let keys = Keys::new(&ns).map_err(zerr)?;
    let session = SessionConfig::client(endpoint).open()?;
    let state_rx = session.declare_subscriber(keys.plant_state()).with(flume::unbounded()).wait().map_err(zerr)?;
    let _plant = launch(&cli.command, endpoint, &ns, "wall")?;
    let mut c = Checker { session, keys, seq: 0 };
    let spec = c.spec(Duration::from_secs_f64(cli.spec_timeout))?;
    c.start(0, 1)?;
    report(
        "wall clock: states at the declared rate",
        (|| {
            let t0 = Instant::now();
            let mut ts = Vec::new();
            while t0.elapsed() < Duration::from_secs(1) {
                match states(&*state_rx, Duration::from_millis(500)) {
                    Some(s) if s.t > 0.0 => ts.push(s.t),
                    Some(_) => {}
                    None => bail!("no state for 500 ms"),
                }
            }
            let gaps: Vec<f64> = ts.windows(2).map(|w| w[1] - w[0]).collect();
            let worst = gaps.iter().cloned().fold(0.0, f64::max);
            if gaps.iter().any(|g| *g < 0.0) {
                bail!("t went backwards");
            }
            if ts.len() < (0.9 / spec.dt) as usize || worst > 2.0 * spec.dt {
                bail!("{} states in 1 s, largest gap {:.1} ms (dt = {} ms)", ts.len(), worst * 1e3, spec.dt * 1e3);
            }
            Ok(format!("{} states in 1 s, largest gap {:.2} ms, dt = {} ms", ts.len(), worst * 1e3, spec.dt * 1e3))
        })(),
        failures,
    );
    Ok(())
}

fn run(cli: Cli) -> Result<u32> {
    let port = std::net::TcpListener::bind("127.0.0.1:0")?.local_addr()?.port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let _router = SessionConfig::router(&endpoint).open().context("starting the router")?;
    println!("checking `{}` against docs/plant-contract.md (router {endpoint})", cli.command.join(" "));
    let mut failures = 0;
    sim_time_checks(&cli, &endpoint, &mut failures)?;
    wall_clock_checks(&cli, &endpoint, &mut failures)?;
    Ok(failures)
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    if !(cli.eval_timeout > 0.0 && cli.spec_timeout > 0.0) {
        eprintln!("error: `--eval-timeout` and `--spec-timeout` must be > 0");
        return ExitCode::from(2);
    }
    match run(cli) {
        Ok(0) => {
            println!("the plant keeps the contract");
            ExitCode::SUCCESS
        }
        Ok(n) => {
            println!("{n} check(s) failed");
            ExitCode::FAILURE
        }
        Err(e) => {
            println!("FAIL  {e:#}");
            ExitCode::FAILURE
        }
    }
}
