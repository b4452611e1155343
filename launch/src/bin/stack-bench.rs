//! `stack-bench`: the stack's transport and real-time figures, printed as a table.
//!
//! 1. Latency added per hop, publish → subscriber callback, for an observation with a 64-dim
//!    state (CBOR-encoded as the nodes do), through the embedded router (client → router →
//!    client, the stack's path) and peer to peer.
//! 2. Wall clock at 1 kHz, (64, 8), no injected latency: the plant's observation-to-application
//!    delay of every command, and the fraction later than 1 ms.
//! 3. Sim time: control steps per second of the whole stack for (8, 8).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context, Result};
use clap::Parser;
use timeless_msgs::{decode, encode, Header, Observation};

/// Benchmarks of the timeless stack.
#[derive(Debug, Parser)]
#[command(name = "stack-bench", version, about)]
struct Cli {
    /// Messages per latency measurement.
    #[arg(long, default_value_t = 20_000)]
    messages: usize,
    /// Seconds of 1 kHz control (one episode is 1 s).
    #[arg(long, default_value_t = 10)]
    seconds: u64,
    /// Episodes of the sim-time throughput run.
    #[arg(long, default_value_t = 30)]
    sim_episodes: u64,
}

fn config(mode: &str, listen: Option<&str>, connect: Option<&str>) -> Result<zenoh::Config> {
    let mut c = zenoh::Config::default();
    let set = |c: &mut zenoh::Config, k: &str, v: String| c.insert_json5(k, &v).map_err(|e| anyhow!("{k}: {e}"));
    set(&mut c, "mode", format!("\"{mode}\""))?;
    set(&mut c, "scouting/multicast/enabled", "false".into())?;
    set(&mut c, "listen/endpoints", listen.map_or("[]".into(), |l| format!("[\"{l}\"]")))?;
    set(&mut c, "connect/endpoints", connect.map_or("[]".into(), |l| format!("[\"{l}\"]")))?;
    Ok(c)
}

fn free_port() -> Result<u16> {
    Ok(std::net::TcpListener::bind("127.0.0.1:0")?.local_addr()?.port())
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

/// One-way latency publish → callback (µs), p50 and p99, both sessions in this process.
async fn hop_latency(messages: usize, via_router: bool) -> Result<(f64, f64)> {
    let port = free_port()?;
    let ep = format!("tcp/127.0.0.1:{port}");
    let (_router, pub_cfg, sub_cfg) = if via_router {
        let router = zenoh::open(config("router", Some(&ep), None)?).await.map_err(|e| anyhow!("{e}"))?;
        (Some(router), config("client", None, Some(&ep))?, config("client", None, Some(&ep))?)
    } else {
        (None, config("peer", None, Some(&ep))?, config("peer", Some(&ep), None)?)
    };
    let sub_session = zenoh::open(sub_cfg).await.map_err(|e| anyhow!("{e}"))?;
    let pub_session = zenoh::open(pub_cfg).await.map_err(|e| anyhow!("{e}"))?;
    let key = "timeless/bench/perception/obs";
    let origin = Instant::now();
    let latencies = Arc::new(Mutex::new(Vec::with_capacity(messages)));
    let sink = latencies.clone();
    let _sub = sub_session
        .declare_subscriber(key)
        .callback(move |sample| {
            let now = origin.elapsed().as_secs_f64();
            if let Ok(obs) = decode::<Observation>(&sample.payload().to_bytes()) {
                sink.lock().expect("lock").push((now - obs.t_sample) * 1e6);
            }
        })
        .await
        .map_err(|e| anyhow!("{e}"))?;
    let publisher = pub_session.declare_publisher(key).await.map_err(|e| anyhow!("{e}"))?;
    let mut obs = Observation {
        header: Header::new(0, 0.0),
        episode: 0,
        t_sample: 0.0,
        x: (0..64).map(|i| i as f64 * 0.1).collect(),
        u_applied: vec![0.0; 8],
        xdot: vec![0.0; 64],
        latency: 0.0,
    };
    // Warm up until the subscription has propagated.
    let warm = Instant::now();
    while latencies.lock().expect("lock").is_empty() {
        obs.t_sample = origin.elapsed().as_secs_f64();
        publisher.put(encode(&obs)).await.map_err(|e| anyhow!("{e}"))?;
        tokio::time::sleep(Duration::from_millis(5)).await;
        if warm.elapsed() > Duration::from_secs(10) {
            bail!("the subscriber never received a message");
        }
    }
    latencies.lock().expect("lock").clear();
    let mut next = tokio::time::Instant::now();
    for i in 0..messages {
        // 5 kHz: above the control rates measured here, without queueing behind each other.
        next += Duration::from_micros(200);
        tokio::time::sleep_until(next).await;
        obs.header.seq = i as u64;
        obs.t_sample = origin.elapsed().as_secs_f64();
        publisher.put(encode(&obs)).await.map_err(|e| anyhow!("{e}"))?;
    }
    tokio::time::sleep(Duration::from_millis(200)).await;
    let mut l = latencies.lock().expect("lock").clone();
    if l.len() < messages * 9 / 10 {
        bail!("only {} of {messages} messages arrived", l.len());
    }
    l.sort_by(f64::total_cmp);
    Ok((percentile(&l, 0.5), percentile(&l, 0.99)))
}

fn launch(dir: &Path, name: &str, text: &str) -> Result<(String, PathBuf)> {
    let file = dir.join(format!("{name}.toml"));
    std::fs::write(&file, text)?;
    let bin = std::env::current_exe()?.parent().ok_or_else(|| anyhow!("no exe folder"))?.join("timeless-launch");
    let runs = dir.join("runs");
    let out = Command::new(bin).arg(&file).arg("--runs-dir").arg(&runs).output().context("running timeless-launch")?;
    let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    if !out.status.success() {
        bail!("timeless-launch failed:\n{text}");
    }
    Ok((text, runs.join("latest")))
}

#[tokio::main]
async fn main() -> Result<()> {
    let cli = Cli::parse();
    println!("## Hop latency, publish → callback, 64-dim observation (CBOR), loopback, {} messages\n", cli.messages);
    println!("| path | p50 µs | p99 µs |");
    println!("|---|---|---|");
    for (name, via_router) in [("client → router → client (the stack)", true), ("peer → peer", false)] {
        let (p50, p99) = hop_latency(cli.messages, via_router).await?;
        println!("| {name} | {p50:.1} | {p99:.1} |");
    }
    let dir = std::env::temp_dir().join(format!("stack-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let common = |name: &str, clock: &str, dt: f64, n: usize, m: usize, episodes: u64| {
        format!(
            "name = \"{name}\"\nclock = \"{clock}\"\ndt = {dt}\n[plant]\nn = {n}\nm = {m}\n[perception]\nerr = 1.0\n[learner]\nmethod = \"ct\"\nepisodes = {episodes}\npolicy_steps = 10\n"
        )
    };
    println!("\n## Wall clock at 1 kHz, (64, 8), no injected latency, {} s of control\n", cli.seconds);
    let (out, _) = launch(&dir, "khz", &common("khz", "wall", 0.001, 64, 8, cli.seconds))?;
    let line = out.lines().find(|l| l.contains("command delay")).ok_or_else(|| anyhow!("no delay line:\n{out}"))?;
    println!("{}", line.split("command delay").nth(1).map(|s| format!("command delay{s}")).unwrap_or_default());
    println!("\n## Sim time, (8, 8), {} episodes: control steps per second of the whole stack\n", cli.sim_episodes);
    let (_, run) = launch(&dir, "sim", &common("sim", "sim", 0.01, 8, 8, cli.sim_episodes))?;
    let csv = std::fs::read_to_string(run.join("eval.csv"))?;
    let (mut steps, mut seconds) = (0.0, 0.0);
    for line in csv.lines().skip(1) {
        let f: Vec<f64> = line.split(',').map(|v| v.parse().unwrap_or(0.0)).collect();
        steps += f[5];
        seconds += f[9];
    }
    println!("{steps:.0} control steps in {seconds:.3} s of collection: {:.0} steps/s", steps / seconds);
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}
