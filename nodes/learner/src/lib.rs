//! The learner node: the agent of Algorithm 1 over the real stack.
//!
//! Runs episodes (reset through `plant/reset`, Start, collect observations until perception's
//! End), keeps the replay buffer, fits the model and trains the policy with core's learners
//! (`--method ct|dt|ce`), publishes each new policy, waits for the plant's evaluation, prints a
//! per-episode line, appends `eval.csv`, rewrites `results.json` (the schema of `timeless-exp`)
//! and checkpoints atomically; `--resume` continues from the checkpoint.

mod checkpoint;

pub use checkpoint::{Checkpoint, EpisodeRow};

use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use anyhow::{anyhow, bail, Context, Result};
use clap::Args;
use nalgebra::DMatrix;
use timeless_core::intervals::IntervalDistribution;
use timeless_core::learner::{Learner, LearnerArgs, LearnerConfig, Method, PolicyKind as CorePolicyKind};
use timeless_core::model::Transition;
use timeless_msgs::{
    ClockMode, Command, EpisodeEvent, EpisodeKind, EpisodeRequest, Eval, Observation, PlantSpec, PlantState,
    PolicyKind, PolicyMsg,
};
use timeless_node::{CommonArgs, Node};
use tokio::sync::mpsc;

/// Flags of the learner node.
#[derive(Debug, Clone, Args)]
pub struct LearnerNodeConfig {
    /// Connection, namespace and clock.
    #[command(flatten)]
    pub common: CommonArgs,
    /// The agent: ct (continuous time), dt (discrete-time baseline), ce (certainty equivalence).
    #[arg(long, default_value = "ct")]
    pub method: String,
    /// Episodes to run.
    #[arg(long, default_value_t = 30)]
    pub episodes: u64,
    /// Seed of the learner's randomness (also recorded as the run's seed).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output folder: eval.csv, results.json, checkpoint.json.
    #[arg(long, default_value = "runs/learner")]
    pub out: PathBuf,
    /// Resume from the checkpoint in --out.
    #[arg(long)]
    pub resume: bool,
    /// Recorded in results.json: the perception's interval error rate e.
    #[arg(long, default_value_t = 1.0)]
    pub err: f64,
    /// Recorded in results.json: the perception's interval family.
    #[arg(long, default_value = "uniform")]
    pub intervals: String,
    /// The learner's settings.
    #[command(flatten)]
    pub learner: LearnerArgs,
}

/// What arrives from the stack while an episode runs.
enum Event {
    Obs(Observation),
    Cmd(Command),
    End(EpisodeEvent),
    Eval(Eval),
}

/// Runs the learner node: the whole experiment, then Shutdown.
pub async fn run(config: LearnerNodeConfig) -> Result<()> {
    let method: Method = config.method.parse()?;
    if config.episodes == 0 {
        bail!("invalid value for `episodes`: must be at least 1");
    }
    let node = Arc::new(Node::start("learner", &config.common).await?);
    let spec: PlantSpec = node.plant_spec().await?;
    let (n, m) = (spec.n, spec.m);
    let q = DMatrix::from_column_slice(n, n, &spec.q);
    let r = DMatrix::from_column_slice(m, m, &spec.r);
    let mut core_config = LearnerConfig::new(method, IntervalDistribution::consistent(spec.dt)?);
    core_config.seed = config.seed;
    config.learner.apply(&mut core_config)?;
    let mut learner = Learner::new(core_config.clone(), q, r, spec.horizon)?;

    let mut state = match (config.resume, Checkpoint::load(&config.out)?) {
        (true, Some(ckpt)) => {
            learner.restore(ckpt.transitions.clone(), &ckpt.params, ckpt.episodes as usize)?;
            tracing::info!(episodes = ckpt.episodes, samples = ckpt.transitions.len(), "resumed from checkpoint");
            ckpt
        }
        (true, None) => {
            tracing::warn!("--resume: no checkpoint in {}, starting fresh", config.out.display());
            Checkpoint { episodes: 0, version: 0, params: vec![], transitions: vec![], rows: vec![], references: None }
        }
        (false, _) => {
            Checkpoint { episodes: 0, version: 0, params: vec![], transitions: vec![], rows: vec![], references: None }
        }
    };
    std::fs::create_dir_all(&config.out).with_context(|| format!("creating {}", config.out.display()))?;

    let (tx, mut rx) = mpsc::unbounded_channel::<Event>();
    let tasks = subscribe(&node, tx).await?;
    node.announce().await?;
    node.wait_for_nodes(&["plant", "perception", "controller"], Duration::from_secs(120)).await?;
    publish_policy(&node, &learner, &core_config, state.version, &spec).await?;
    println!("episode  eval_cost      optimum        ratio    interval min/mean/max (ms)  samples");
    for episode in state.episodes..config.episodes {
        let reset = EpisodeRequest { header: node.header(0.0), episode };
        let _: PlantState =
            node.query(&node.keys.reset(), &reset, Duration::from_secs(30)).await.context("plant/reset")?;
        let start = EpisodeEvent {
            header: node.header(0.0),
            episode,
            kind: EpisodeKind::Start,
            policy_version: state.version,
            samples: 0,
        };
        node.put(&node.keys.episode(), &start).await?;
        let timeout = match node.clock {
            ClockMode::SimTime => Duration::from_secs(120),
            ClockMode::WallClock => Duration::from_secs_f64(spec.horizon + 15.0),
        };
        let collect_start = std::time::Instant::now();
        let (obs, cmds, samples) = collect(&mut rx, episode, timeout).await?;
        let collect_seconds = collect_start.elapsed().as_secs_f64();
        let transitions = transitions(&obs, &cmds, method);
        let hs: Vec<f64> =
            obs.windows(2).map(|w| (w[1].t_sample + w[1].latency) - (w[0].t_sample + w[0].latency)).collect();
        state.transitions.extend(transitions.iter().cloned());
        learner.observe(transitions)?;
        let train_seconds = learner.train()?;
        learner.finish_episode();
        state.version += 1;
        publish_policy(&node, &learner, &core_config, state.version, &spec).await?;
        let eval = wait_eval(&mut rx, state.version).await?;
        let (lo, hi) = hs.iter().fold((f64::INFINITY, 0.0f64), |(a, b), &h| (a.min(h), b.max(h)));
        let mean = hs.iter().sum::<f64>() / hs.len().max(1) as f64;
        let row = EpisodeRow {
            episode,
            eval_cost: eval.eval_cost,
            optimum: eval.optimum,
            train_seconds,
            samples,
            interval_min: if hs.is_empty() { 0.0 } else { lo },
            interval_mean: mean,
            interval_max: hi,
            collect_seconds,
        };
        println!(
            "{:>7}  {:<13.6} {:<13.6} {:<8.4} {:>6.2} / {:>6.2} / {:>6.2}           {}",
            episode,
            row.eval_cost,
            row.optimum,
            row.eval_cost / row.optimum,
            row.interval_min * 1e3,
            row.interval_mean * 1e3,
            row.interval_max * 1e3,
            samples
        );
        state.rows.push(row);
        state.references = Some((eval.optimum, eval.static_optimum, eval.zero_cost));
        state.episodes = episode + 1;
        state.params = learner.policy().params().to_vec();
        state.save(&config.out)?;
        write_results(&config, &spec, method, &state)?;
    }
    node.put(
        &node.keys.episode(),
        &EpisodeEvent {
            header: node.header(0.0),
            episode: config.episodes,
            kind: EpisodeKind::Shutdown,
            policy_version: state.version,
            samples: 0,
        },
    )
    .await?;
    for t in tasks {
        t.abort();
    }
    Node::finish(node).await;
    Ok(())
}

async fn subscribe(node: &Arc<Node>, tx: mpsc::UnboundedSender<Event>) -> Result<Vec<tokio::task::JoinHandle<()>>> {
    let z = |e: zenoh::Error| anyhow!("{e}");
    let mut tasks = Vec::new();
    macro_rules! forward {
        ($key:expr, $ty:ty, $what:literal, $wrap:expr) => {{
            let sub = node.session.declare_subscriber($key).await.map_err(z)?;
            let (node, tx) = (node.clone(), tx.clone());
            tasks.push(tokio::spawn(async move {
                while let Ok(sample) = sub.recv_async().await {
                    if let Some(msg) = node.decode::<$ty>($what, &sample.payload().to_bytes()) {
                        if tx.send($wrap(msg)).is_err() {
                            break;
                        }
                    }
                }
            }));
        }};
    }
    forward!(node.keys.obs(), Observation, "obs", Event::Obs);
    forward!(node.keys.cmd(), Command, "cmd", Event::Cmd);
    forward!(node.keys.episode(), EpisodeEvent, "episode", Event::End);
    forward!(node.keys.eval(), Eval, "eval", Event::Eval);
    Ok(tasks)
}

/// Observations and commands of `episode`, until perception reports its End.
async fn collect(
    rx: &mut mpsc::UnboundedReceiver<Event>,
    episode: u64,
    timeout: Duration,
) -> Result<(Vec<Observation>, HashMap<u64, Command>, u64)> {
    let (mut obs, mut cmds) = (Vec::new(), HashMap::new());
    let deadline = tokio::time::Instant::now() + timeout;
    loop {
        let event = tokio::time::timeout_at(deadline, rx.recv())
            .await
            .map_err(|_| anyhow!("episode {episode}: perception did not report its end within {timeout:?}"))?
            .ok_or_else(|| anyhow!("the session closed"))?;
        match event {
            Event::Obs(o) if o.episode == episode => obs.push(o),
            Event::Cmd(c) if c.episode == episode => {
                if let Some(k) = c.obs_seq {
                    cmds.insert(k, c);
                }
            }
            Event::End(e) if e.episode == episode && e.kind == EpisodeKind::End => {
                // Take what is already queued; the lockstep made the plant receive the last
                // command before perception could report the End.
                while let Ok(ev) = rx.try_recv() {
                    match ev {
                        Event::Obs(o) if o.episode == episode => obs.push(o),
                        Event::Cmd(c) if c.episode == episode => {
                            if let Some(k) = c.obs_seq {
                                cmds.insert(k, c);
                            }
                        }
                        _ => {}
                    }
                }
                obs.sort_by(|a, b| a.t_sample.total_cmp(&b.t_sample));
                return Ok((obs, cmds, e.samples));
            }
            _ => {}
        }
    }
}

/// Consecutive observations as transitions; u is what the method regresses on.
fn transitions(obs: &[Observation], cmds: &HashMap<u64, Command>, method: Method) -> Vec<Transition> {
    obs.windows(2)
        .filter_map(|w| {
            let (a, b) = (&w[0], &w[1]);
            // CT and CE fit ẋ(t) = f(x, u) at the sample instant: the control in effect then.
            // DT fits x_{k+1} = F x_k + G u_k: the command computed for this observation.
            let u = match method {
                Method::Dt => cmds.get(&a.header.seq).map(|c| c.u.clone())?,
                Method::Ct | Method::Ce => a.u_applied.clone(),
            };
            Some(Transition {
                t: a.t_sample,
                h: b.t_sample - a.t_sample,
                x: a.x.clone(),
                u,
                xdot: a.xdot.clone(),
                x_next: b.x.clone(),
            })
        })
        .collect()
}

async fn wait_eval(rx: &mut mpsc::UnboundedReceiver<Event>, version: u64) -> Result<Eval> {
    let deadline = tokio::time::Instant::now() + Duration::from_secs(300);
    loop {
        let event = tokio::time::timeout_at(deadline, rx.recv())
            .await
            .map_err(|_| anyhow!("no evaluation of policy {version} from the plant"))?
            .ok_or_else(|| anyhow!("the session closed"))?;
        if let Event::Eval(e) = event {
            if e.policy_version == version {
                return Ok(e);
            }
        }
    }
}

async fn publish_policy(
    node: &Node,
    learner: &Learner,
    config: &LearnerConfig,
    version: u64,
    spec: &PlantSpec,
) -> Result<()> {
    let (n, m) = (spec.n, spec.m);
    let (kind, params) = match (config.method, learner.certainty_equivalent()) {
        (Method::Ce, Some(ce)) => {
            let knots: Vec<f64> = (0..=100).map(|i| spec.horizon * i as f64 / 100.0).collect();
            let params = knots.iter().flat_map(|&t| ce.gain(t).as_slice().to_vec()).collect();
            (PolicyKind::TimeVaryingLinear { n, m, knots }, params)
        }
        (Method::Ce, None) => (PolicyKind::Linear { n, m, bias: false }, vec![0.0; m * n]),
        _ => {
            let kind = match config.policy {
                CorePolicyKind::Linear { bias } => PolicyKind::Linear { n, m, bias },
                CorePolicyKind::Mlp { hidden } => PolicyKind::Mlp { n, m, hidden },
            };
            (kind, learner.policy().params().to_vec())
        }
    };
    let msg = PolicyMsg { header: node.header(0.0), version, kind, params, exploration_std: config.exploration_std };
    node.put(&node.keys.policy(), &msg).await
}

fn write_results(config: &LearnerNodeConfig, spec: &PlantSpec, method: Method, state: &Checkpoint) -> Result<()> {
    let mut csv =
        String::from("episode,eval_cost,optimum,ratio,train_seconds,samples,interval_min,interval_mean,interval_max,collect_seconds\n");
    for r in &state.rows {
        csv.push_str(&format!(
            "{},{},{},{},{},{},{},{},{},{}\n",
            r.episode,
            r.eval_cost,
            r.optimum,
            r.eval_cost / r.optimum,
            r.train_seconds,
            r.samples,
            r.interval_min,
            r.interval_mean,
            r.interval_max,
            r.collect_seconds
        ));
    }
    checkpoint::write_atomic(&config.out.join("eval.csv"), csv.as_bytes())?;
    let (optimum, static_optimum, zero_cost) = state.references.unwrap_or((f64::NAN, f64::NAN, f64::NAN));
    let results = serde_json::json!({
        "experiment": "stack",
        "runs": [{
            "method": method.name(),
            "n": spec.n,
            "m": spec.m,
            "dt": spec.dt,
            "err": config.err,
            "intervals": config.intervals,
            "seed": config.seed,
            "optimum": optimum,
            "static_optimum": static_optimum,
            "zero_cost": zero_cost,
            "episodes": state.rows.iter().map(|r| serde_json::json!({
                "episode": r.episode, "eval_cost": r.eval_cost, "train_seconds": r.train_seconds
            })).collect::<Vec<_>>(),
        }]
    });
    checkpoint::write_atomic(&config.out.join("results.json"), serde_json::to_vec_pretty(&results)?.as_slice())
}
