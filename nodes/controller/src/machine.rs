//! The controller's state machine.

use nalgebra::DVector;
use std::collections::BTreeMap;
use timeless_core::eval::latency_cost::predict;
use timeless_core::model::AffineModel;

use timeless_core::policy::ControlLaw;
use timeless_core::sim::seeds;
use timeless_msgs::{ClockMode, Command, ControllerSpec, EpisodeEvent, EpisodeKind, Header, Observation, PolicyMsg};
use timeless_node::{wire, EpisodeGate, Event, Machine, QueryId, Rejections, StartVerdict};

/// What the controller reacts to.
#[derive(Debug, Clone, PartialEq)]
pub enum ControllerIn {
    /// A policy from the learner.
    Policy(PolicyMsg),
    /// Start, End or Shutdown.
    Episode(EpisodeEvent),
    /// An observation from perception.
    Obs(Observation),
    /// A query of `controller/spec`.
    Spec(QueryId<ControllerSpec>),
}

/// What the controller emits.
#[derive(Debug, Clone, PartialEq)]
pub enum ControllerOut {
    /// `controller/cmd`.
    Cmd(Command),
    /// The reply to a query of `controller/spec`.
    Spec(QueryId<ControllerSpec>, ControllerSpec),
}

/// The controller node's machine.
pub struct ControllerMachine {
    clock: ClockMode,
    n: usize,
    m: usize,
    seed: u64,
    watchdog: f64,
    gate: EpisodeGate,
    policies: BTreeMap<u64, (ControlLaw, f64)>,
    running: bool,
    last_obs: f64,
    tripped: bool,
    seq: u64,
    scratch: Vec<f64>,
    safe: Vec<f64>,
    compensate: bool,
    models: BTreeMap<u64, AffineModel>,
    /// This attempt's commands: the time from which each holds, and the control.
    history: Vec<(f64, DVector<f64>)>,
    rejections: Rejections,
    shutdown: bool,
    /// Sim time: an observation that arrived before its Start or its policy (they travel on
    /// other links and can be overtaken); it is answered when they arrive, not lost to a retry.
    early: Option<(f64, Observation)>,
}

/// Policies kept: the current episode's, the next one's, and one spare for a late swap.
const KEPT_POLICIES: usize = 3;

impl ControllerMachine {
    /// A controller for a plant of dimensions (n, m); the watchdog trips after `watchdog` seconds.
    pub fn new(clock: ClockMode, n: usize, m: usize, seed: u64, watchdog: f64) -> Self {
        Self {
            clock,
            n,
            m,
            seed,
            watchdog,
            gate: EpisodeGate::new(),
            policies: BTreeMap::new(),
            running: false,
            last_obs: 0.0,
            tripped: false,
            seq: 0,
            scratch: Vec::new(),
            safe: vec![0.0; m],
            compensate: false,
            models: BTreeMap::new(),
            history: Vec::new(),
            rejections: Rejections::default(),
            shutdown: false,
            early: None,
        }
    }

    /// The safe command: the plant's control set point u* (zero unless its spec says otherwise).
    pub fn with_safe_command(mut self, u_star: &[f64]) -> Self {
        if u_star.len() == self.m && u_star.iter().all(|v| v.is_finite()) {
            self.safe = u_star.to_vec();
        }
        self
    }

    /// Acts on the state predicted at delivery, not the observed one: the learner's model
    /// (published with the policy) integrated from the capture over the commands sent since.
    pub fn with_compensation(mut self, on: bool) -> Self {
        self.compensate = on;
        self
    }

    /// What `controller/spec` answers.
    pub fn spec(&self) -> ControllerSpec {
        ControllerSpec {
            header: Header::new(0, 0.0),
            compensate: if self.compensate { "model" } else { "none" }.into(),
            watchdog: self.watchdog,
        }
    }

    fn header(&mut self, t: f64) -> Header {
        self.seq += 1;
        Header::new(self.seq, t)
    }

    fn policy(&mut self, msg: PolicyMsg) {
        if !self.gate.admits_version(msg.version) {
            return self.rejections.reject("policy", format_args!("version {} is not this run's", msg.version));
        }
        match wire::law_from_msg(&msg, self.n, self.m) {
            Ok(law) => {
                if !self.policies.contains_key(&msg.version) {
                    tracing::info!(version = msg.version, "policy received");
                }
                self.policies.insert(msg.version, (law, msg.exploration_std));
                while self.policies.len() > KEPT_POLICIES {
                    self.policies.pop_first();
                }
                match &msg.model {
                    Some(model) if (model.n, model.m) == (self.n, self.m) => {
                        self.models.insert(msg.version, wire::model_from_msg(model));
                        while self.models.len() > KEPT_POLICIES {
                            self.models.pop_first();
                        }
                    }
                    _ => {}
                }
            }
            Err(e) => self.rejections.reject("policy", format_args!("{e}")),
        }
    }

    /// The law the current episode runs with. Sim time: exactly its version (determinism);
    /// wall clock: the newest at or below it, else zero.
    fn law(&self) -> Option<(u64, &ControlLaw, f64)> {
        let version = self.gate.version()?;
        match self.clock {
            ClockMode::SimTime => self.policies.get(&version).map(|(l, s)| (version, l, *s)),
            ClockMode::WallClock => self.policies.range(..=version).next_back().map(|(v, (l, s))| (*v, l, *s)),
        }
    }

    fn observe(&mut self, now: f64, obs: Observation, out: &mut Vec<ControllerOut>) {
        if obs.x.len() != self.n {
            return self
                .rejections
                .reject("observation", format_args!("{} state entries, n = {}", obs.x.len(), self.n));
        }
        let current = self.gate.is_current(obs.episode, obs.attempt);
        let ahead = match self.gate.current() {
            None => true,
            Some((episode, attempt)) => (obs.episode, obs.attempt) > (episode, attempt),
        };
        let missing_law = current && self.law().is_none();
        if self.clock == ClockMode::SimTime && ((!current && ahead) || missing_law) {
            if let Some((_, old)) = self.early.replace((now, obs)) {
                self.rejections.reject("observation", format_args!("episode {} attempt {}", old.episode, old.attempt));
            }
            return;
        }
        if !current {
            return self
                .rejections
                .reject("observation", format_args!("episode {} attempt {}", obs.episode, obs.attempt));
        }
        let mut u = vec![0.0; self.m];
        let mut scratch = std::mem::take(&mut self.scratch);
        let t = obs.t_delivered;
        let chosen = self.law().map(|(version, law, std)| {
            match self.models.get(&version).filter(|_| self.compensate) {
                Some(model) => {
                    let x = predict(model, &obs.x, obs.t_capture, t, &self.history).unwrap_or_else(|_| obs.x.clone());
                    law.control_into(t, &x, &mut u, &mut scratch);
                }
                None => law.control_into(obs.t_capture, &obs.x, &mut u, &mut scratch),
            }
            (version, std)
        });
        self.scratch = scratch;
        let version = match chosen {
            Some((version, std)) => {
                seeds::add_exploration(&mut u, std, self.seed, obs.episode, obs.header.seq);
                version
            }
            None => 0, // wall clock: no policy yet, so u = 0 (sim time held the observation above)
        };
        if !u.iter().all(|v| v.is_finite()) {
            tracing::warn!(version, "policy produced a non-finite control; sending the safe command");
            u.copy_from_slice(&self.safe);
        }
        self.last_obs = now;
        self.tripped = false;
        if self.compensate {
            self.history.push((t, DVector::from_column_slice(&u)));
            if self.history.len() > 1024 {
                self.history.drain(..512);
            }
        }
        let header = self.header(t);
        out.push(ControllerOut::Cmd(Command {
            header,
            episode: obs.episode,
            attempt: obs.attempt,
            obs_seq: Some(obs.header.seq),
            t,
            u,
            policy_version: version,
        }));
    }

    /// Answers the held early observation once its Start and policy are in.
    fn answer_early(&mut self, out: &mut Vec<ControllerOut>) {
        let ready = |o: &Observation| self.gate.is_current(o.episode, o.attempt) && self.law().is_some();
        if self.early.as_ref().is_some_and(|(_, o)| ready(o)) {
            let (at, obs) = self.early.take().expect("checked");
            self.observe(at, obs, out);
        }
    }
}

impl Machine for ControllerMachine {
    type In = ControllerIn;
    type Out = ControllerOut;

    fn handle(&mut self, now: f64, event: Event<ControllerIn>, out: &mut Vec<ControllerOut>) {
        match event {
            Event::Input(ControllerIn::Policy(p)) => {
                self.policy(p);
                self.answer_early(out);
            }
            Event::Input(ControllerIn::Episode(ev)) => match ev.kind {
                EpisodeKind::Start => match self.gate.start(ev.episode, ev.attempt, ev.policy_version) {
                    StartVerdict::Follow => {
                        self.history.clear();
                        self.running = true;
                        self.last_obs = now;
                        self.tripped = false;
                        self.answer_early(out);
                    }
                    StartVerdict::Same => {}
                    StartVerdict::Foreign => {
                        self.rejections.reject("Start", format_args!("foreign episode {}", ev.episode))
                    }
                },
                EpisodeKind::End if self.gate.is_current(ev.episode, ev.attempt) => self.running = false,
                EpisodeKind::End => {}
                EpisodeKind::Shutdown if self.gate.admits_shutdown(ev.episode) => self.shutdown = true,
                EpisodeKind::Shutdown => {
                    self.rejections.reject("Shutdown", format_args!("foreign episode {}", ev.episode))
                }
            },
            Event::Input(ControllerIn::Obs(obs)) => self.observe(now, obs, out),
            Event::Input(ControllerIn::Spec(q)) => out.push(ControllerOut::Spec(q, self.spec())),
            Event::Tick => {
                let Some((episode, attempt)) = self.gate.current() else { return };
                if self.running && !self.tripped && now >= self.last_obs + self.watchdog {
                    tracing::warn!(episode, "no observation for {:.3} s: safe command", self.watchdog);
                    self.tripped = true;
                    let header = self.header(0.0);
                    out.push(ControllerOut::Cmd(Command {
                        header,
                        episode,
                        attempt,
                        obs_seq: None,
                        t: 0.0,
                        u: self.safe.clone(),
                        policy_version: 0,
                    }));
                }
            }
            Event::Start | Event::Peer { .. } => {}
        }
    }

    fn deadline(&self) -> Option<f64> {
        (self.clock == ClockMode::WallClock && self.running && !self.tripped).then_some(self.last_obs + self.watchdog)
    }

    fn finished(&self) -> bool {
        self.shutdown
    }

    fn rejected(&self) -> u64 {
        self.rejections.count()
    }
}
