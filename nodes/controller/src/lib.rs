//! The controller node: keeps the latest policy (versioned, swapped atomically), computes
//! u = π(x) (+ the policy's exploration noise) on every observation and publishes
//! `controller/cmd`. A watchdog publishes the safe command (zero) when observations stop for
//! more than `watchdog`·dt (wall clock). It never publishes a non-finite command.

use std::sync::Arc;
use std::time::Duration;

use anyhow::{anyhow, bail, Result};
use clap::Args;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use timeless_msgs::{ClockMode, Command, EpisodeEvent, EpisodeKind, Observation, PolicyMsg};
use timeless_node::{CommonArgs, ControlLaw, Node};
use tokio::sync::{watch, Mutex};

/// Flags of the controller node.
#[derive(Debug, Clone, Args)]
pub struct ControllerConfig {
    /// Connection, namespace and clock.
    #[command(flatten)]
    pub common: CommonArgs,
    /// Seed of the exploration noise (observation k of episode e uses (seed, e, k)).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Watchdog: publish the safe command after this many nominal intervals without an observation.
    #[arg(long, default_value_t = 5.0)]
    pub watchdog: f64,
}

/// The active policy and what it is for.
struct Active {
    version: u64,
    law: ControlLaw,
    exploration_std: f64,
}

/// Runs the controller node until a Shutdown episode event or Ctrl-C.
pub async fn run(config: ControllerConfig) -> Result<()> {
    if !(config.watchdog.is_finite() && config.watchdog > 0.0) {
        bail!("invalid value for `watchdog`: {} (must be > 0)", config.watchdog);
    }
    let node = Arc::new(Node::start("controller", &config.common).await?);
    let spec = node.plant_spec().await?;
    let (n, m) = (spec.n, spec.m);
    let active = Arc::new(Mutex::new(Active { version: 0, law: ControlLaw::zero(n, m), exploration_std: 0.0 }));
    let (version_tx, version_rx) = watch::channel(0u64);
    let z = |e: zenoh::Error| anyhow!("{e}");

    let policy_sub = node.session.declare_subscriber(node.keys.policy()).await.map_err(z)?;
    let policy_task = {
        let (node, active) = (node.clone(), active.clone());
        tokio::spawn(async move {
            while let Ok(sample) = policy_sub.recv_async().await {
                let Some(msg) = node.decode::<PolicyMsg>("policy", &sample.payload().to_bytes()) else { continue };
                match ControlLaw::from_msg(&msg, n, m) {
                    Ok(law) => {
                        let mut a = active.lock().await;
                        if msg.version >= a.version {
                            *a = Active { version: msg.version, law, exploration_std: msg.exploration_std };
                            drop(a);
                            let _ = version_tx.send(msg.version);
                            tracing::info!(version = msg.version, "policy swapped");
                        }
                    }
                    Err(e) => tracing::warn!("rejected policy {}: {e}", msg.version),
                }
            }
        })
    };

    // The episode's required policy version (sim time waits for it: determinism).
    let (episode_tx, episode_rx) = watch::channel((u64::MAX, 0u64));
    let events = node.session.declare_subscriber(node.keys.episode()).await.map_err(z)?;
    let (shutdown_tx, mut shutdown_rx) = watch::channel(false);
    let events_task = {
        let node = node.clone();
        tokio::spawn(async move {
            while let Ok(sample) = events.recv_async().await {
                let Some(ev) = node.decode::<EpisodeEvent>("episode", &sample.payload().to_bytes()) else { continue };
                match ev.kind {
                    EpisodeKind::Start => {
                        let _ = episode_tx.send((ev.episode, ev.policy_version));
                    }
                    EpisodeKind::Shutdown => {
                        let _ = shutdown_tx.send(true);
                    }
                    _ => {}
                }
            }
        })
    };

    let last_obs = Arc::new(Mutex::new(tokio::time::Instant::now()));
    let obs_sub = node.session.declare_subscriber(node.keys.obs()).await.map_err(z)?;
    let obs_task = {
        let (node, active, last_obs) = (node.clone(), active.clone(), last_obs.clone());
        let (mut version_rx, mut episode_rx) = (version_rx.clone(), episode_rx.clone());
        let seed = config.seed;
        tokio::spawn(async move {
            while let Ok(sample) = obs_sub.recv_async().await {
                let Some(obs) = node.decode::<Observation>("obs", &sample.payload().to_bytes()) else { continue };
                if obs.x.len() != n {
                    tracing::warn!("dropped observation with {} state entries (n = {n})", obs.x.len());
                    continue;
                }
                *last_obs.lock().await = tokio::time::Instant::now();
                if node.clock == ClockMode::SimTime {
                    // Lockstep: the episode must run with the policy it was started with.
                    let _ = episode_rx.wait_for(|(ep, _)| *ep == obs.episode).await;
                    let required = episode_rx.borrow().1;
                    let _ = version_rx.wait_for(|v| *v >= required).await;
                }
                let a = active.lock().await;
                let mut u = a.law.control(obs.t_sample, &obs.x);
                if a.exploration_std > 0.0 {
                    let mut rng = ChaCha8Rng::seed_from_u64(
                        seed.wrapping_mul(0x94d0_49bb_1331_11eb)
                            ^ obs.episode.wrapping_mul(0x2545_f491)
                            ^ obs.header.seq,
                    );
                    for v in &mut u {
                        let z: f64 = StandardNormal.sample(&mut rng);
                        *v += a.exploration_std * z;
                    }
                }
                let version = a.version;
                drop(a);
                if !u.iter().all(|v| v.is_finite()) {
                    tracing::warn!(version, "policy produced a non-finite control; sending the safe command");
                    u = vec![0.0; m];
                }
                let cmd = Command {
                    header: node.header(obs.t_sample + obs.latency),
                    episode: obs.episode,
                    obs_seq: Some(obs.header.seq),
                    t: obs.t_sample + obs.latency,
                    u,
                    policy_version: version,
                };
                if let Err(e) = node.put(&node.keys.cmd(), &cmd).await {
                    tracing::warn!("{e:#}");
                }
            }
        })
    };

    // Wall-clock watchdog: observations stopped while an episode runs.
    let watchdog_task = if node.clock == ClockMode::WallClock {
        let (node, last_obs) = (node.clone(), last_obs.clone());
        let timeout = Duration::from_secs_f64(config.watchdog * spec.dt);
        let episode_rx = episode_rx.clone();
        Some(tokio::spawn(async move {
            let mut tripped = false;
            loop {
                tokio::time::sleep(timeout / 2).await;
                let silent = last_obs.lock().await.elapsed() > timeout;
                let episode = episode_rx.borrow().0;
                if silent && !tripped && episode != u64::MAX {
                    tracing::warn!(episode, "no observation for {timeout:?}: safe command");
                    let cmd = Command {
                        header: node.header(0.0),
                        episode,
                        obs_seq: None,
                        t: 0.0,
                        u: vec![0.0; m],
                        policy_version: 0,
                    };
                    let _ = node.put(&node.keys.cmd(), &cmd).await;
                }
                tripped = silent;
            }
        }))
    } else {
        None
    };

    node.announce().await?;
    let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?;
    // Streams created once: a signal between two polls of a select loop is not lost.
    let mut int = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::interrupt())?;
    tokio::select! {
        _ = shutdown_rx.wait_for(|s| *s) => {}
        _ = int.recv() => {}
        _ = term.recv() => {}
    }
    for t in [Some(policy_task), Some(events_task), Some(obs_task), watchdog_task].into_iter().flatten() {
        t.abort();
    }
    Node::finish(node).await;
    Ok(())
}
