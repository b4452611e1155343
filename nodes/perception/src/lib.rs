//! The perception node: samples the plant on an inconsistent schedule and delivers each sample
//! as `perception/obs`, after a latency, possibly dropping some.
//!
//! The delivery schedule is what makes the control interval inconsistent: consecutive
//! deliveries are `--intervals` apart (uniform U[dt/e, dt·e] as in the paper, normal
//! N(dt, (jitter·dt)²) truncated at dt/10, or exponential with mean dt). Each delivered sample is
//! `--latency` seconds old (sim time; in wall-clock mode the transport adds its own). The
//! controller acts on delivery, so the learner sees exactly these intervals.

mod schedule;

pub use schedule::{Schedule, ScheduleKind};

use std::sync::Arc;
use std::time::Duration;

use anyhow::{anyhow, bail, Result};
use clap::Args;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use timeless_msgs::{ClockMode, EpisodeEvent, EpisodeKind, Observation, PlantSpec, PlantState, SampleRequest};
use timeless_node::{CommonArgs, Node};
use tokio::sync::Mutex;

/// Flags of the perception node.
#[derive(Debug, Clone, Args)]
pub struct PerceptionConfig {
    /// Connection, namespace and clock.
    #[command(flatten)]
    pub common: CommonArgs,
    /// Nominal interval dt between deliveries.
    #[arg(long, default_value_t = 0.01)]
    pub dt: f64,
    /// Interval distribution: uniform (U[dt/e, dt·e]), normal (N(dt, (jitter·dt)²)), exponential (mean dt).
    #[arg(long, default_value = "uniform")]
    pub intervals: String,
    /// Error rate e ≥ 1 of the uniform distribution (1 = consistent).
    #[arg(long, default_value_t = 1.0)]
    pub err: f64,
    /// Relative standard deviation of the normal distribution.
    #[arg(long, default_value_t = 0.25)]
    pub jitter: f64,
    /// Age of each delivered sample in seconds (sim time; wall clock adds the transport's).
    #[arg(long, default_value_t = 0.0)]
    pub latency: f64,
    /// Probability that a sample is dropped instead of delivered.
    #[arg(long, default_value_t = 0.0)]
    pub drop: f64,
    /// Seed of the schedule and the drops (episode e uses (seed, e)).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

impl PerceptionConfig {
    fn schedule(&self) -> Result<Schedule> {
        let kind = match self.intervals.as_str() {
            "uniform" => ScheduleKind::Uniform { err: self.err },
            "normal" => ScheduleKind::Normal { jitter: self.jitter },
            "exponential" => ScheduleKind::Exponential,
            other => bail!("invalid value for `intervals`: `{other}` (expected uniform, normal or exponential)"),
        };
        if !(self.latency.is_finite() && self.latency >= 0.0) {
            bail!("invalid value for `latency`: {} (must be >= 0)", self.latency);
        }
        if !(0.0..1.0).contains(&self.drop) {
            bail!("invalid value for `drop`: {} (must be in [0, 1))", self.drop);
        }
        Schedule::new(kind, self.dt)
    }
}

/// Runs the perception node until a Shutdown episode event or Ctrl-C.
pub async fn run(config: PerceptionConfig) -> Result<()> {
    let schedule = config.schedule()?;
    let node = Arc::new(Node::start("perception", &config.common).await?);
    let spec: PlantSpec = node.plant_spec().await?;
    let latest: Arc<Mutex<Option<PlantState>>> = Arc::new(Mutex::new(None));
    let z = |e: zenoh::Error| anyhow!("{e}");
    let state_task = if node.clock == ClockMode::WallClock {
        let sub = node.session.declare_subscriber(node.keys.plant_state()).await.map_err(z)?;
        let (node, latest) = (node.clone(), latest.clone());
        Some(tokio::spawn(async move {
            while let Ok(sample) = sub.recv_async().await {
                if let Some(state) = node.decode::<PlantState>("plant/state", &sample.payload().to_bytes()) {
                    *latest.lock().await = Some(state);
                }
            }
        }))
    } else {
        None
    };
    let events = node.session.declare_subscriber(node.keys.episode()).await.map_err(z)?;
    node.announce().await?;
    let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?;
    // Streams created once: a signal between two polls of a select loop is not lost.
    let mut int = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::interrupt())?;
    loop {
        let sample = tokio::select! {
            s = events.recv_async() => match s { Ok(s) => s, Err(_) => break },
            _ = int.recv() => break,
            _ = term.recv() => break,
        };
        let Some(ev) = node.decode::<EpisodeEvent>("episode", &sample.payload().to_bytes()) else { continue };
        match ev.kind {
            EpisodeKind::Start => {
                let delivered = match node.clock {
                    ClockMode::SimTime => episode_sim(&node, &config, &schedule, &spec, ev.episode).await,
                    ClockMode::WallClock => episode_wall(&node, &config, &schedule, &spec, ev.episode, &latest).await,
                };
                let samples = match delivered {
                    Ok(n) => n,
                    Err(e) => {
                        tracing::error!("episode {}: {e:#}", ev.episode);
                        0
                    }
                };
                let end = EpisodeEvent {
                    header: node.header(spec.horizon),
                    episode: ev.episode,
                    kind: EpisodeKind::End,
                    policy_version: ev.policy_version,
                    samples,
                };
                node.put(&node.keys.episode(), &end).await?;
            }
            EpisodeKind::Shutdown => break,
            _ => {}
        }
    }
    if let Some(t) = state_task {
        t.abort();
    }
    Node::finish(node).await;
    Ok(())
}

fn rng_for(seed: u64, episode: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed.wrapping_mul(0xbf58_476d_1ce4_e5b9) ^ episode)
}

/// Sim time: sample the plant in lockstep at each delivery time.
async fn episode_sim(
    node: &Node,
    config: &PerceptionConfig,
    schedule: &Schedule,
    spec: &PlantSpec,
    episode: u64,
) -> Result<u64> {
    let mut rng = rng_for(config.seed, episode);
    let (mut t, mut delivered, mut waiting, mut index) = (0.0, 0u64, None, 0u64);
    let end = spec.horizon * (1.0 - 1e-9);
    while t < end {
        let sample_at = (t - config.latency).max(0.0);
        let req = SampleRequest { header: node.header(t), episode, t: sample_at.max(0.0), wait_for_obs: waiting };
        let state: PlantState = node.query(&node.keys.sample(), &req, Duration::from_secs(60)).await?;
        let dropped = config.drop > 0.0 && rng.random::<f64>() < config.drop;
        waiting = None;
        if !dropped {
            // The id is the episode-local index: deterministic, unlike the publisher's counter.
            let obs = Observation {
                header: timeless_msgs::Header::new(index, t),
                episode,
                t_sample: state.t,
                x: state.x,
                u_applied: state.u,
                xdot: state.xdot,
                latency: t - state.t,
            };
            waiting = Some(obs.header.seq);
            node.put(&node.keys.obs(), &obs).await?;
            delivered += 1;
        }
        index += 1;
        t += schedule.sample(&mut rng);
    }
    // The plant must hold the last command too before the next episode's reset.
    if let Some(k) = waiting {
        let req = SampleRequest { header: node.header(spec.horizon), episode, t: spec.horizon, wait_for_obs: Some(k) };
        let _: PlantState = node.query(&node.keys.sample(), &req, Duration::from_secs(60)).await?;
    }
    Ok(delivered)
}

/// Wall clock: deliver the freshest plant state at each delivery time.
async fn episode_wall(
    node: &Node,
    config: &PerceptionConfig,
    schedule: &Schedule,
    spec: &PlantSpec,
    episode: u64,
    latest: &Mutex<Option<PlantState>>,
) -> Result<u64> {
    let mut rng = rng_for(config.seed, episode);
    let start = tokio::time::Instant::now();
    let mut next = start;
    let (mut delivered, mut index) = (0u64, 0u64);
    loop {
        tokio::time::sleep_until(next).await;
        let Some(state) = latest.lock().await.clone() else {
            next += Duration::from_secs_f64(schedule.sample(&mut rng));
            continue;
        };
        if state.episode != episode {
            next += Duration::from_secs_f64(schedule.sample(&mut rng));
            if start.elapsed().as_secs_f64() > spec.horizon + 5.0 {
                bail!("the plant never reported episode {episode}");
            }
            continue;
        }
        if state.t >= spec.horizon {
            break;
        }
        let dropped = config.drop > 0.0 && rng.random::<f64>() < config.drop;
        if !dropped {
            if config.latency > 0.0 {
                tokio::time::sleep(Duration::from_secs_f64(config.latency)).await;
            }
            let now_ns = timeless_msgs::Header::new(0, 0.0).wall_time_ns;
            let age = now_ns.saturating_sub(state.header.wall_time_ns) as f64 * 1e-9;
            let obs = Observation {
                header: timeless_msgs::Header::new(index, state.t + age),
                episode,
                t_sample: state.t,
                x: state.x,
                u_applied: state.u,
                xdot: state.xdot,
                latency: age,
            };
            node.put(&node.keys.obs(), &obs).await?;
            delivered += 1;
        }
        index += 1;
        next += Duration::from_secs_f64(schedule.sample(&mut rng));
    }
    Ok(delivered)
}
