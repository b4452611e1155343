//! Raw Zenoh's floor at 1 kHz: two hops through a raw pong at the stack's rate and priority.

use std::process::Command;
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context, Result};
use timeless_msgs::encode;
use timeless_node::{Mode, SessionConfig};
use zenoh::Wait;

use crate::pingpong::{keys, observation, pong_topic, start_pong, warm_up, PongPath};

/// The floor's sends: a sequence number, padded to the size of the stack's observation.
fn numbered(seq: u64, size: usize) -> Vec<u8> {
    let mut bytes = seq.to_le_bytes().to_vec();
    bytes.resize(size.max(8), 0);
    bytes
}

/// Raw Zenoh at 1 kHz for `seconds`: each message's round trip through a raw pong (two hops,
/// as a command's perception → controller → plant), sent on an absolute 1 ms schedule. Prints
/// one `floor` line in the plant's `command delay` format (lost messages count as late).
pub fn floor(seconds: u64, rt_priority: Option<i32>) -> Result<()> {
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
pub fn run_floor(seconds: u64, rt_priority: Option<i32>) -> Result<String> {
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
