//! The plant node's event loop, for both clocks.

use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context, Result};
use clap::Args;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use timeless_msgs::{
    Clock, ClockMode, Command, EpisodeEvent, EpisodeKind, EpisodeRequest, Eval, PlantSpec, PlantState, PolicyMsg,
    SampleRequest,
};
use timeless_node::{CommonArgs, ControlLaw, Node};
use tokio::sync::{Mutex, Notify};

use crate::plant::{LqrPlant, Plant};

/// Flags of the plant node.
#[derive(Debug, Clone, Args)]
pub struct PlantConfig {
    /// Connection, namespace and clock.
    #[command(flatten)]
    pub common: CommonArgs,
    /// State dimension n.
    #[arg(long, default_value_t = 8)]
    pub n: usize,
    /// Control dimension m.
    #[arg(long, default_value_t = 8)]
    pub m: usize,
    /// Task seed: `LqrTask::random(n, m, seed)`; x0 of episode e is drawn from (seed, e).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Nominal control interval dt (reported in plant/spec).
    #[arg(long, default_value_t = 0.01)]
    pub dt: f64,
    /// Wall clock: rate of plant/state publications (Hz).
    #[arg(long, default_value_t = 1000.0)]
    pub state_rate: f64,
}

impl PlantConfig {
    fn validate(&self) -> Result<()> {
        if self.n == 0 {
            bail!("invalid value for `n`: must be at least 1");
        }
        if self.m == 0 {
            bail!("invalid value for `m`: must be at least 1");
        }
        if !(self.dt.is_finite() && self.dt > 0.0) {
            bail!("invalid value for `dt`: {} (must be > 0)", self.dt);
        }
        if !(self.state_rate.is_finite() && self.state_rate > 0.0) {
            bail!("invalid value for `state-rate`: {} (must be > 0)", self.state_rate);
        }
        Ok(())
    }
}

/// What the simulation holds between events.
struct SimState {
    plant: LqrPlant,
    episode: u64,
    t: f64,
    started: Instant,
    /// Sim time: commands not yet in effect, by time.
    pending: Vec<Command>,
    /// Sim time: observations of this episode whose command has arrived.
    answered: std::collections::HashSet<u64>,
    /// Wall clock: observation-to-application delay of every command (seconds).
    delays: Vec<f64>,
}

impl SimState {
    /// Advances to `target`, switching to each pending command at its time.
    fn advance_to(&mut self, target: f64) -> Result<()> {
        self.pending.sort_by(|a, b| a.t.total_cmp(&b.t));
        while let Some(cmd) = self.pending.first() {
            if cmd.t > target {
                break;
            }
            let cmd = self.pending.remove(0);
            self.plant.advance((cmd.t - self.t).max(0.0))?;
            self.t = self.t.max(cmd.t);
            self.plant.set_control(&cmd.u);
        }
        self.plant.advance((target - self.t).max(0.0))?;
        self.t = self.t.max(target);
        Ok(())
    }

    fn x0(&self, seed: u64, episode: u64) -> Vec<f64> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ episode);
        (0..self.plant.n()).map(|_| StandardNormal.sample(&mut rng)).collect()
    }
}

fn state_msg(node: &Node, sim: &SimState) -> PlantState {
    PlantState {
        header: node.header(sim.t),
        episode: sim.episode,
        t: sim.t,
        x: sim.plant.state().to_vec(),
        u: sim.plant.control().to_vec(),
        xdot: sim.plant.derivative(),
    }
}

/// Runs the plant node until a Shutdown episode event or Ctrl-C.
pub async fn run(config: PlantConfig) -> Result<()> {
    config.validate()?;
    let node = Arc::new(Node::start("plant", &config.common).await?);
    let plant = match node.clock {
        // Real time: events at arbitrary instants, stepped in exact 1 µs quanta.
        ClockMode::WallClock => LqrPlant::new(config.n, config.m, config.seed)?.with_time_quantum(1e-6)?,
        ClockMode::SimTime => LqrPlant::new(config.n, config.m, config.seed)?,
    };
    let (n, m) = (config.n, config.m);
    let spec = {
        let (q, r) = plant.cost();
        PlantSpec {
            header: node.header(0.0),
            n,
            m,
            horizon: plant.horizon(),
            q: q.as_slice().to_vec(),
            r: r.as_slice().to_vec(),
            x0_std: 1.0,
            dt: config.dt,
            simulator: plant.name().to_string(),
            mode: node.clock,
        }
    };
    let sim = Arc::new(Mutex::new(SimState {
        plant,
        episode: 0,
        t: 0.0,
        started: Instant::now(),
        pending: Vec::new(),
        answered: Default::default(),
        delays: Vec::new(),
    }));
    let arrived = Arc::new(Notify::new());
    let z = |e: zenoh::Error| anyhow!("{e}");

    // Commands.
    let cmd_sub = node.session.declare_subscriber(node.keys.cmd()).await.map_err(z)?;
    let cmd_task = {
        let (node, sim, arrived) = (node.clone(), sim.clone(), arrived.clone());
        tokio::spawn(async move {
            while let Ok(sample) = cmd_sub.recv_async().await {
                let Some(cmd) = node.decode::<Command>("cmd", &sample.payload().to_bytes()) else { continue };
                if cmd.u.len() != m {
                    tracing::warn!("dropped command with {} entries (m = {m})", cmd.u.len());
                    continue;
                }
                let mut s = sim.lock().await;
                if cmd.episode != s.episode {
                    continue;
                }
                match node.clock {
                    ClockMode::SimTime => {
                        if let Some(k) = cmd.obs_seq {
                            s.answered.insert(k);
                        }
                        s.pending.push(cmd);
                        drop(s);
                        arrived.notify_waiters();
                    }
                    ClockMode::WallClock => {
                        // The arrival is the application: advance with the old control, then switch.
                        let now = s.started.elapsed().as_secs_f64();
                        if let Err(e) = s.advance_to(now) {
                            tracing::error!("advancing the plant: {e}");
                        }
                        s.plant.set_control(&cmd.u);
                        if cmd.obs_seq.is_some() {
                            s.delays.push(now - cmd.t);
                        }
                    }
                }
            }
        })
    };

    // plant/spec.
    let spec_q = node.session.declare_queryable(node.keys.spec()).await.map_err(z)?;
    let spec_task = {
        let spec = spec.clone();
        tokio::spawn(async move {
            while let Ok(query) = spec_q.recv_async().await {
                let _ = query.reply(query.key_expr().clone(), timeless_msgs::encode(&spec)).await;
            }
        })
    };

    // plant/reset.
    let reset_q = node.session.declare_queryable(node.keys.reset()).await.map_err(z)?;
    let reset_task = {
        let (node, sim) = (node.clone(), sim.clone());
        let seed = config.seed;
        tokio::spawn(async move {
            while let Ok(query) = reset_q.recv_async().await {
                let bytes = query.payload().map(|p| p.to_bytes().into_owned()).unwrap_or_default();
                let Some(req) = node.decode::<EpisodeRequest>("reset", &bytes) else {
                    let _ = query.reply_err("malformed reset request").await;
                    continue;
                };
                let mut s = sim.lock().await;
                let x0 = s.x0(seed, req.episode);
                s.plant.reset(&x0);
                s.episode = req.episode;
                s.t = 0.0;
                s.started = Instant::now();
                s.pending.clear();
                s.answered.clear();
                let msg = state_msg(&node, &s);
                drop(s);
                let _ = query.reply(query.key_expr().clone(), timeless_msgs::encode(&msg)).await;
            }
        })
    };

    // plant/sample (sim time only): lockstep.
    let sample_task = if node.clock == ClockMode::SimTime {
        let sample_q = node.session.declare_queryable(node.keys.sample()).await.map_err(z)?;
        let (node, sim, arrived) = (node.clone(), sim.clone(), arrived.clone());
        Some(tokio::spawn(async move {
            while let Ok(query) = sample_q.recv_async().await {
                let bytes = query.payload().map(|p| p.to_bytes().into_owned()).unwrap_or_default();
                let Some(req) = node.decode::<SampleRequest>("sample", &bytes) else {
                    let _ = query.reply_err("malformed sample request").await;
                    continue;
                };
                let reply = lockstep_sample(&sim, &arrived, &req).await;
                match reply {
                    Ok(()) => {
                        let s = sim.lock().await;
                        let msg = state_msg(&node, &s);
                        drop(s);
                        let _ = query.reply(query.key_expr().clone(), timeless_msgs::encode(&msg)).await;
                        let _ = node.put(&node.keys.plant_state(), &msg).await;
                        let _ = node.put(&node.keys.clock(), &Clock { header: node.header(msg.t), t: msg.t }).await;
                    }
                    Err(e) => {
                        let _ = query.reply_err(e.to_string()).await;
                    }
                }
            }
        }))
    } else {
        None
    };

    // Wall clock: publish the state at a fixed rate.
    let ticker = if node.clock == ClockMode::WallClock {
        let (node, sim) = (node.clone(), sim.clone());
        let period = Duration::from_secs_f64(1.0 / config.state_rate);
        Some(tokio::spawn(async move {
            let mut interval = tokio::time::interval(period);
            interval.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
            loop {
                interval.tick().await;
                let mut s = sim.lock().await;
                let now = s.started.elapsed().as_secs_f64();
                if let Err(e) = s.advance_to(now) {
                    tracing::error!("advancing the plant: {e}");
                }
                let msg = state_msg(&node, &s);
                drop(s);
                let _ = node.put(&node.keys.plant_state(), &msg).await;
            }
        }))
    } else {
        None
    };

    // Evaluate every published policy on the true dynamics.
    let policy_sub = node.session.declare_subscriber(node.keys.policy()).await.map_err(z)?;
    let eval_task = {
        let (node, sim) = (node.clone(), sim.clone());
        tokio::spawn(async move {
            while let Ok(sample) = policy_sub.recv_async().await {
                let Some(policy) = node.decode::<PolicyMsg>("policy", &sample.payload().to_bytes()) else { continue };
                let law = match ControlLaw::from_msg(&policy, n, m) {
                    Ok(law) => law,
                    Err(e) => {
                        tracing::warn!("cannot evaluate policy {}: {e}", policy.version);
                        continue;
                    }
                };
                let sim = sim.clone();
                let evaluated = tokio::task::spawn_blocking(move || {
                    // Evaluate on a copy of the task: the simulation must not wait for this.
                    let (plant_refs, task) = {
                        let s = sim.blocking_lock();
                        (s.plant.references(), s.plant.task().clone())
                    };
                    let cost = crate::plant::evaluate_on(&task, &law);
                    (cost, plant_refs.wait())
                })
                .await;
                let Ok((Some(eval_cost), Some(refs))) = evaluated else {
                    tracing::warn!("policy {} could not be evaluated", policy.version);
                    continue;
                };
                let msg = Eval {
                    header: node.header(0.0),
                    episode: policy.version.saturating_sub(1),
                    policy_version: policy.version,
                    eval_cost,
                    optimum: refs.optimum,
                    static_optimum: refs.static_optimum,
                    zero_cost: refs.zero_cost,
                    method: String::new(),
                };
                if let Err(e) = node.put(&node.keys.eval(), &msg).await {
                    tracing::warn!("{e:#}");
                }
            }
        })
    };

    node.announce().await?;
    wait_for_shutdown(&node).await?;
    log_delays(&sim.lock().await.delays);
    for task in
        [Some(cmd_task), Some(spec_task), Some(reset_task), sample_task, ticker, Some(eval_task)].into_iter().flatten()
    {
        task.abort();
    }
    Node::finish(node).await;
    Ok(())
}

/// Logs the observation-to-application delay of the commands (wall clock).
fn log_delays(delays: &[f64]) {
    if delays.is_empty() {
        return;
    }
    let mut d = delays.to_vec();
    d.sort_by(f64::total_cmp);
    let q = |p: f64| d[((d.len() - 1) as f64 * p).round() as usize] * 1e3;
    let late = d.iter().filter(|&&x| x > 1e-3).count();
    tracing::info!(
        "command delay (observation to application): n={} p50={:.3}ms p99={:.3}ms max={:.3}ms late(>1ms)={}",
        d.len(),
        q(0.5),
        q(0.99),
        q(1.0),
        late
    );
}

/// Sim time: waits for the command answering `wait_for_obs`, then advances to `req.t`.
async fn lockstep_sample(sim: &Mutex<SimState>, arrived: &Notify, req: &SampleRequest) -> Result<()> {
    if let Some(k) = req.wait_for_obs {
        let deadline = tokio::time::Instant::now() + Duration::from_secs(30);
        loop {
            let notified = arrived.notified();
            {
                let s = sim.lock().await;
                if s.episode != req.episode {
                    bail!("sample for episode {} but the plant is in episode {}", req.episode, s.episode);
                }
                if s.answered.contains(&k) {
                    break;
                }
            }
            if tokio::time::timeout_at(deadline, notified).await.is_err() {
                bail!("no command for observation {k} within 30 s");
            }
        }
    }
    let mut s = sim.lock().await;
    if req.t + 1e-12 < s.t {
        bail!("sample time {} is before the plant's time {}", req.t, s.t);
    }
    s.advance_to(req.t).context("advancing the plant")
}

/// Returns on an `episode` Shutdown event, Ctrl-C or SIGTERM.
pub(crate) async fn wait_for_shutdown(node: &Node) -> Result<()> {
    let sub = node.session.declare_subscriber(node.keys.episode()).await.map_err(|e| anyhow!("{e}"))?;
    let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?;
    // Streams created once: a signal between two polls of a select loop is not lost.
    let mut int = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::interrupt())?;
    loop {
        tokio::select! {
            sample = sub.recv_async() => {
                let Ok(sample) = sample else { return Ok(()) };
                if let Some(ev) = node.decode::<EpisodeEvent>("episode", &sample.payload().to_bytes()) {
                    if ev.kind == EpisodeKind::Shutdown {
                        return Ok(());
                    }
                }
            }
            _ = int.recv() => return Ok(()),
            _ = term.recv() => return Ok(()),
        }
    }
}
