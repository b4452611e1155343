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
//!
//! The stack runs on its own Zenoh runtime parameters (`timeless_node::runtime`); every raw
//! figure is measured twice, on Zenoh's defaults and on the stack's, in processes of their own.

mod floor;
mod key_values;
mod pingpong;

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{anyhow, bail, Context, Result};
use clap::{Parser, Subcommand};
use timeless_launch::{LaunchSpec, Links};
use timeless_msgs::encode;
use timeless_node::runtime::{DEFAULT_ZENOH_RUNTIME, STACK_ZENOH_RUNTIME};
use timeless_node::{Clock, Mode};

use floor::{floor, run_floor};
use key_values::field;
use pingpong::{latency, observation, ping, pong, PongPath};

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
    /// (internal) The ping side of a latency measurement: starts its pong, prints p50 and p99.
    Ping {
        /// Raw Zenoh or the stack's shell on the pong side.
        #[arg(long, value_enum)]
        path: PongPath,
        /// client (through a router this process hosts) or peer.
        #[arg(long, value_enum)]
        mode: Mode,
        /// Round trips.
        #[arg(long)]
        messages: usize,
    },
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
        for node in timeless_msgs::ROBOT_NODES {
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
/// before each run (on Zenoh's runtime defaults and on the stack's), and where a step goes.
fn sim_time(dir: &Path, sim_episodes: u64, runs: usize, messages: usize, runtime: &str) -> Result<()> {
    println!("\n## Sim time, (8, 8), {sim_episodes} episodes a run: control steps per second (3 messages per step), each run right after its ceilings: three raw hops (1 / 3·p50), ping-pong of {messages} round trips on Zenoh's runtime defaults and on the stack's\n");
    println!("| links | run | stack steps/s | raw hop p50 µs, Zenoh's defaults | ceiling | ratio | raw hop p50 µs, the stack's runtime | ceiling | ratio |");
    println!("|---|---|---|---|---|---|---|---|---|");
    let episodes = sim_episodes as i64;
    let mut split = Vec::new();
    let mut ratios: Vec<(&str, f64, f64)> = Vec::new();
    for run in 1..=runs {
        for (name, links, mode) in [("router", Links::Router, Mode::Client), ("peer", Links::Peer, Mode::Peer)] {
            let (default_p50, _) = latency(messages, mode, PongPath::Raw, DEFAULT_ZENOH_RUNTIME)?;
            let (p50, _) = latency(messages, mode, PongPath::Raw, runtime)?;
            let mut spec = stack_spec(&format!("sim-{name}-{run}"), Clock::Sim, 0.01, 8, 8, episodes, false);
            spec.links = links;
            let (_, dir) = launch(dir, &spec)?;
            let (steps, rate) = steps_per_second(&dir)?;
            let (default_ceiling, ceiling) = (1e6 / (3.0 * default_p50), 1e6 / (3.0 * p50));
            println!(
                "| {name} | {run} | {rate:.0} | {default_p50:.1} | {default_ceiling:.0} | {:.2} | {p50:.1} | {ceiling:.0} | {:.2} |",
                rate / default_ceiling,
                rate / ceiling
            );
            ratios.push((name, rate / default_ceiling, rate / ceiling));
            let per_step = |seconds: f64| seconds / steps * 1e6;
            let mut nodes = Vec::new();
            for node in timeless_msgs::ROBOT_NODES {
                nodes.push(per_step(shell_seconds(&dir, node, "work_us")?));
            }
            nodes.push(per_step(shell_seconds(&dir, "learner", "work_us")? - training_seconds(&dir)?));
            nodes.push(per_step(shell_seconds(&dir, "plant", "ahead_us")?));
            split.push((name, run, 1e6 / rate, 3.0 * p50, nodes));
        }
    }
    for name in ["router", "peer"] {
        let mine: Vec<_> = ratios.iter().filter(|(n, ..)| *n == name).collect();
        let met = |ratio: fn(&&(&str, f64, f64)) -> f64| mine.iter().filter(|r| ratio(r) >= 0.8).count();
        println!(
            "{name}: ratio ≥ 0.8 in {} of {} runs against Zenoh's defaults, in {} against the stack's runtime",
            met(|r| r.1),
            mine.len(),
            met(|r| r.2)
        );
    }
    println!("\n### Where a sim-time control step goes (µs per step, the raw hops on the stack's runtime; each node's own time from its shell's `work_us`: the control path's three in series with the hops, the learner's copies, without its training, on the other core beside them; the plant's work ahead, the next round's exact steps made while the observation travels, from `ahead_us`)\n");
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
    // Before any thread: the launcher, its nodes and the floor inherit it.
    timeless_node::use_stack_runtime();
    let runtime = std::env::var(timeless_node::runtime::ZENOH_RUNTIME).unwrap_or_else(|_| STACK_ZENOH_RUNTIME.into());
    let cli = Cli::parse();
    match cli.role {
        Some(Role::Ping { path, mode, messages }) => return ping(messages, mode, path),
        Some(Role::Pong { path, mode, connect }) => return pong(path, mode, &connect),
        Some(Role::Floor { seconds, rt_priority }) => return floor(seconds, rt_priority),
        None => {}
    }
    println!(
        "## Hop latency, one-way (RTT/2), ping-pong between two processes, 64-dim observation (CBOR, {} B), {} round trips\n",
        encode(&observation()).len(),
        cli.messages
    );
    println!("(stack: the shell in wall clock, the machine on its own thread; sim time's inline: on the thread that received the message, as plant, perception and controller run in sim time; the stack's Zenoh runtime: `{runtime}`, raw measured on it and on Zenoh's defaults; ratios against raw on the stack's runtime)\n");
    println!("| path | stack | raw p50 µs, Zenoh's defaults | raw p50 µs | raw p99 µs | stack p50 µs | stack p99 µs | p50 ratio | p99 ratio |");
    println!("|---|---|---|---|---|---|---|---|---|");
    for (name, mode) in [("client → router → client", Mode::Client), ("peer → peer", Mode::Peer)] {
        let (d50, _) = latency(cli.messages, mode, PongPath::Raw, DEFAULT_ZENOH_RUNTIME)?;
        let (r50, r99) = latency(cli.messages, mode, PongPath::Raw, &runtime)?;
        for (shell, path) in [("wall clock", PongPath::Stack), ("sim time, inline", PongPath::Inline)] {
            let (s50, s99) = latency(cli.messages, mode, path, &runtime)?;
            let ratios = (s50 / r50, s99 / r99);
            println!(
                "| {name} | {shell} | {d50:.1} | {r50:.1} | {r99:.1} | {s50:.1} | {s99:.1} | {:.2} | {:.2} |",
                ratios.0, ratios.1
            );
        }
    }
    let dir = std::env::temp_dir().join(format!("stack-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    if cli.sim_episodes > 0 && cli.sim_runs > 0 {
        sim_time(&dir, cli.sim_episodes, cli.sim_runs, cli.messages, &runtime)?;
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
