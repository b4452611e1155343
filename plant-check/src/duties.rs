//! One check per duty of docs/plant-contract.md, each returning what it saw (PASS) or why
//! the plant broke the duty (FAIL).

use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Result};
use timeless_msgs::{
    decode, encode, ClockMode, Command, Due, Eval, Heartbeat, PlantSpec, PlantState, PolicyKind, PolicyMsg, Schedule,
    X0Distribution,
};
use zenoh::Wait;

use crate::probe::{next_state, zerr, Listener, Probe};

/// PlantSpec: it answers, decodes, describes a valid task, and says the clock it was given.
pub fn spec(spec: &PlantSpec) -> Result<String> {
    timeless_node::wire::task_from_spec(spec).map_err(|e| anyhow!("{e}"))?;
    if spec.mode != ClockMode::SimTime {
        bail!("mode is {:?} under --clock=sim", spec.mode);
    }
    Ok(format!("{} (n, m) = ({}, {}), T = {}, dt = {}", spec.simulator, spec.n, spec.m, spec.horizon, spec.dt))
}

/// Liveliness: the token `alive/plant` is declared.
pub fn liveliness(alive: &Listener) -> Result<String> {
    alive.recv_timeout(Duration::from_secs(10)).map(|_| "declared".into()).map_err(|_| anyhow!("none in 10 s"))
}

/// Heartbeat: `heartbeat/plant` about ten times a second, naming the plant.
pub fn heartbeat(beats: &Listener) -> Result<String> {
    let t0 = Instant::now();
    let mut n = 0;
    while t0.elapsed() < Duration::from_secs(1) {
        let Ok(s) = beats.recv_timeout(Duration::from_millis(300)) else { bail!("silent for 300 ms") };
        let hb = decode::<Heartbeat>(&s.payload().to_bytes()).map_err(|e| anyhow!("{e}"))?;
        if hb.node != "plant" {
            bail!("heartbeat names node `{}`", hb.node);
        }
        n += 1;
    }
    if n < 7 {
        bail!("{n} heartbeats in 1 s");
    }
    Ok(format!("{n} in 1 s"))
}

/// What one sim-time episode of three due samples gave: the states, and whether the plant
/// waited for each command before the next sample.
pub struct Lockstep {
    /// The three samples and the final state.
    pub states: Vec<PlantState>,
    /// No sample came before the command answering the previous one.
    pub waited: bool,
}

/// Runs attempt `attempt` of episode 0 with three due samples, answering each with u = 0.1.
pub fn run_lockstep(probe: &mut Probe, states: &Listener, spec: &PlantSpec, attempt: u64) -> Result<Lockstep> {
    let dt = spec.dt;
    let due: Vec<Due> =
        (0..3).map(|k| Due { index: k, sample_at: k as f64 * dt, deliver_at: k as f64 * dt + 0.25 * dt }).collect();
    probe.start(0, attempt)?;
    let schedule = Schedule { header: probe.header(), episode: 0, attempt, due: due.clone() };
    probe.put(&probe.keys.schedule(), &schedule)?;
    let mut got = Vec::new();
    let mut waited = true;
    for d in &due {
        let s = next_state(states, Duration::from_secs(10)).ok_or_else(|| anyhow!("no sample {}", d.index))?;
        if s.index != Some(d.index) || (s.t - d.sample_at).abs() > 1e-9 || s.attempt != attempt {
            let (index, t, a) = (s.index, s.t, s.attempt);
            bail!("expected sample {} at t = {}, got {index:?} at t = {t} (attempt {a})", d.index, d.sample_at);
        }
        // Nothing may come before the command for this sample.
        if next_state(states, Duration::from_millis(200)).is_some() {
            waited = false;
        }
        let u = vec![0.1; spec.m];
        let obs_seq = Some(d.index);
        let cmd =
            Command { header: probe.header(), episode: 0, attempt, obs_seq, t: d.deliver_at, u, policy_version: 0 };
        probe.put(&probe.keys.cmd(), &cmd)?;
        got.push(s);
    }
    let last = next_state(states, Duration::from_secs(10)).ok_or_else(|| anyhow!("no final state"))?;
    if last.index.is_some() || (last.t - spec.horizon).abs() > 1e-9 {
        bail!("the final state is {:?} at t = {} (expected none at T = {})", last.index, last.t, spec.horizon);
    }
    got.push(last);
    Ok(Lockstep { states: got, waited })
}

/// Clock duty (sim time): each sample at its `sample_at`, the next only after its command, the
/// final state at T, every state of the declared dimensions.
pub fn lockstep(run: &Lockstep, spec: &PlantSpec) -> Result<String> {
    if !run.waited {
        bail!("a sample came before the command for the previous one");
    }
    if run.states.iter().any(|s| s.x.len() != spec.n || s.u.len() != spec.m || s.xdot.len() != spec.n) {
        bail!("a state has the wrong dimensions");
    }
    Ok("each sample at its sample_at, the next only after its command, the final state at T".into())
}

fn inside_x0(spec: &PlantSpec, x: &[f64]) -> bool {
    match &spec.x0 {
        X0Distribution::Uniform { low, high } => x.iter().zip(low.iter().zip(high)).all(|(v, (l, h))| l <= v && v <= h),
        X0Distribution::Normal { mean, std } => {
            x.iter().zip(mean.iter().zip(std)).all(|(v, (m, s))| (v - m).abs() <= 6.0 * s + 1e-12)
        }
    }
}

/// Reset duty: x0 from the declared distribution with u = 0, the same x0 again on a retried
/// attempt of the episode, and the commands applied.
pub fn reset(first: &Lockstep, retried: &Lockstep, spec: &PlantSpec) -> Result<String> {
    let (a, b) = (&first.states, &retried.states);
    if !inside_x0(spec, &a[0].x) {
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
}

/// Evaluation duty: a zero linear policy of version 1 gets an Eval with a cost ≥ 0.
pub fn evaluation(probe: &mut Probe, evals: &Listener, spec: &PlantSpec, patience: Duration) -> Result<String> {
    let kind = PolicyKind::Linear { n: spec.n, m: spec.m, bias: false };
    let params = vec![0.0; spec.n * spec.m];
    let policy = PolicyMsg { header: probe.header(), version: 1, kind, params, exploration_std: 0.0, model: None };
    probe.put(&probe.keys.policy(), &policy)?;
    let deadline = Instant::now() + patience;
    while let Some(left) = deadline.checked_duration_since(Instant::now()) {
        let Ok(s) = evals.recv_timeout(left) else { break };
        let e = decode::<Eval>(&s.payload().to_bytes()).map_err(|e| anyhow!("the eval does not decode: {e}"))?;
        if e.policy_version == 1 {
            if !(e.eval_cost >= 0.0) {
                bail!("eval_cost = {}", e.eval_cost);
            }
            return Ok(format!("eval_cost {:.4}, reference {:?}", e.eval_cost, e.reference_cost));
        }
    }
    bail!("no eval within {} s", patience.as_secs_f64())
}

/// A re-sent policy: the same version again gets its Eval again (from the plant's cache).
pub fn resent_policy(probe: &mut Probe, evals: &Listener, spec: &PlantSpec, patience: Duration) -> Result<String> {
    while evals.try_recv().is_ok() {}
    evaluation(probe, evals, spec, patience).map(|_| "the Eval of version 1 published again".into())
}

/// Malformed input: garbage on every topic the plant reads and on its queryable; it lives on,
/// counts them in its heartbeat, and still answers its spec.
pub fn malformed(probe: &mut Probe, beats: &Listener) -> Result<String> {
    let garbage: [&[u8]; 4] = [b"\xff\x00garbage", b"", &encode(&"a string")[..], &encode(&42u8)[..]];
    for g in garbage {
        let k = &probe.keys;
        for key in [k.episode().key(), k.schedule().key(), k.cmd().key(), k.policy().key()] {
            probe.writer(key).put(key, g.to_vec()).wait().map_err(zerr)?;
        }
        let _ =
            probe.session.get(probe.keys.spec().key()).payload(g.to_vec()).timeout(Duration::from_millis(200)).wait();
    }
    std::thread::sleep(Duration::from_millis(300)); // let the garbage be handled: no event to wait on
    let deadline = Instant::now() + Duration::from_secs(3);
    let mut malformed = 0;
    while Instant::now() < deadline && malformed == 0 {
        let Ok(s) = beats.recv_timeout(Duration::from_millis(500)) else {
            bail!("the heartbeat stopped after malformed input (did the plant die?)");
        };
        if let Ok(hb) = decode::<Heartbeat>(&s.payload().to_bytes()) {
            malformed = hb.malformed;
        }
    }
    if malformed == 0 {
        bail!("the heartbeat counts no malformed message");
    }
    probe.spec(Duration::from_secs(5))?;
    Ok(format!("alive, counted {malformed} malformed, still answers its spec"))
}

/// Clock duty (wall clock): states at the declared rate, time never going back.
pub fn wall_rate(states: &Listener, spec: &PlantSpec) -> Result<String> {
    let t0 = Instant::now();
    let mut ts = Vec::new();
    while t0.elapsed() < Duration::from_secs(1) {
        match next_state(states, Duration::from_millis(500)) {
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
    let (n, worst_ms, dt_ms) = (ts.len(), worst * 1e3, spec.dt * 1e3);
    if n < (0.9 / spec.dt) as usize || worst > 2.0 * spec.dt {
        bail!("{n} states in 1 s, largest gap {worst_ms:.1} ms (dt = {dt_ms} ms)");
    }
    Ok(format!("{n} states in 1 s, largest gap {worst_ms:.2} ms, dt = {dt_ms} ms"))
}
