//! The launcher's shell: runs the [`LaunchMachine`] over tokio. Liveliness, heartbeats, exits,
//! signals and the machine's deadline are its events; spawns, signals, log lines and the exit
//! code are what it carries out.

use std::collections::VecDeque;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{anyhow, Result};
use timeless_msgs::{decode, Heartbeat, Keys};
use timeless_node::{Event, Machine};
use tokio::signal::unix::{signal, SignalKind};
use zenoh::sample::SampleKind;

use crate::child::Children;
use crate::machine::{LaunchIn, LaunchMachine, LaunchOut};
use crate::plan::Run;
use crate::spec_check::check_spec;
use crate::Cli;

/// Runs the stack `cli` names; returns the launcher's exit code.
pub async fn run(cli: Cli) -> Result<ExitCode> {
    let run = Run::prepare(&cli).await?;
    let keys = Keys::new(&run.file.ns)?;
    let zerr = |e: zenoh::Error| anyhow!("{e}");
    let alive = run.session.liveliness().declare_subscriber(keys.alive_fleet()).history(true).await.map_err(zerr)?;
    let beats = run.session.declare_subscriber(keys.heartbeat_fleet().key().to_string()).await.map_err(zerr)?;
    // Streams created once: a signal between two polls of the loop is not lost.
    let (mut term, mut int) = (signal(SignalKind::terminate())?, signal(SignalKind::interrupt())?);
    let (exit_tx, mut exits) = tokio::sync::mpsc::unbounded_channel();
    let mut children = Children::new(exit_tx.clone());
    let mut machine = LaunchMachine::new(run.machine_plan());
    let origin = Instant::now();
    let mut events = VecDeque::from([Event::Start]);
    let code = 'run: loop {
        while let Some(event) = events.pop_front() {
            let mut out = Vec::new();
            machine.handle(origin.elapsed().as_secs_f64(), event, &mut out);
            for command in out {
                match command {
                    LaunchOut::Spawn { node, restarted } => {
                        let spec = run.node(&node);
                        let args = spec.args(&run.flags, run.zenoh_configs.get(&node).map(|p| p.as_path()), restarted);
                        // Its pid reaches the machine before any later event.
                        let spawned = children.spawn(spec, &run.bin_dir, args, &spec.log_file(&run.run_dir));
                        events.push_back(Event::Input(spawned));
                    }
                    LaunchOut::Signal { pid, signal, .. } => crate::child::signal(pid, signal),
                    LaunchOut::CheckSpec { node } => {
                        let check = check_spec(run.session.clone(), keys.clone(), node, exit_tx.clone());
                        tokio::spawn(check);
                    }
                    LaunchOut::Log(line) => eprintln!("[launch] {line}"),
                    LaunchOut::Exit(code) => break 'run code,
                }
            }
        }
        let deadline = machine.deadline().map(|d| origin + Duration::from_secs_f64(d));
        let sleep = tokio::time::sleep_until(deadline.unwrap_or(origin + Duration::from_secs(86_400)).into());
        let event = tokio::select! {
            sample = alive.recv_async() => {
                let sample = sample.map_err(|_| anyhow!("the launcher's session closed"))?;
                let up = sample.kind() == SampleKind::Put;
                keys.fleet_node_of(sample.key_expr().as_str()).map(|node| Event::Peer { node, up })
            }
            sample = beats.recv_async() => {
                let sample = sample.map_err(|_| anyhow!("the launcher's session closed"))?;
                heartbeat(&keys, sample.key_expr().as_str(), &sample.payload().to_bytes())
            }
            Some(exit) = exits.recv() => Some(Event::Input(exit)),
            _ = sleep, if deadline.is_some() => Some(Event::Tick),
            _ = int.recv() => Some(Event::Input(LaunchIn::Signal)),
            _ = term.recv() => Some(Event::Input(LaunchIn::Signal)),
        };
        events.extend(event);
    };
    children.flush(Duration::from_millis(300)).await;
    let _ = run.session.close().await;
    drop(run.router);
    for name in ["results.json", "eval.csv"] {
        let _ = std::fs::copy(run.run_dir.join("learner").join(name), run.run_dir.join(name));
    }
    Ok(ExitCode::from(code))
}

/// A heartbeat as the machine's event, its node named as the launcher names it (a fleet
/// robot's node says `plant`; the launcher knows it as `robot/<i>/plant`). Anything else on
/// the key is ignored.
fn heartbeat(keys: &Keys, key: &str, payload: &[u8]) -> Option<Event<LaunchIn>> {
    let mut beat = decode::<Heartbeat>(payload).ok()?;
    let name = keys.fleet_node_of_heartbeat(key).filter(|n| n.rsplit('/').next() == Some(beat.node.as_str()))?;
    beat.node = name;
    Some(Event::Input(LaunchIn::Heartbeat(beat)))
}
