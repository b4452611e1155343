//! The plant's state machine: a simulator driven by Start, schedules and commands, in either clock.
//!
//! Sim time (lockstep): perception's schedule lists every due sample (sample time, delivery
//! time). The plant advances to each sample time as soon as every command that holds before
//! it has arrived, publishes the sample, and after the last command advances to T and
//! publishes a final state. Three messages per control step: sample, observation, command.
//!
//! Wall clock: the plant advances to *now* on every command and state tick, and publishes its
//! state at the state rate until T.

use std::sync::Arc;

use timeless_core::eval::{Evaluate, Evaluation, LatencyScore, References};
use timeless_core::sim::seeds;
use timeless_core::sim::simulator::Simulator;
use timeless_msgs::{
    ClockMode, Command, Due, EpisodeEvent, EpisodeKind, Eval, Header, PlantSpec, PlantState, PolicyMsg, Schedule,
};

use crate::evaluation::{EvaluationCache, Request};
use timeless_node::{wire, EpisodeGate, Event, Machine, QueryId, Rejections, StartVerdict};

/// What the plant reacts to.
#[derive(Debug)]
pub enum PlantIn {
    /// Start or Shutdown from the learner.
    Episode(EpisodeEvent),
    /// Perception's schedule of due samples (sim time).
    Schedule(Schedule),
    /// A command from the controller.
    Cmd(Command),
    /// A policy to evaluate.
    Policy(PolicyMsg),
    /// A `plant/spec` query.
    Spec(QueryId<PlantSpec>),
    /// A job finished: the cost of a policy version.
    Evaluated {
        /// The version.
        version: u64,
        /// Its true cost and state deviations.
        evaluation: Evaluation,
        /// Its cost through perception's pipeline, where scored.
        latency: Option<LatencyScore>,
    },
    /// Perception's spec (`perception/info`): the pipeline policies are also scored through.
    Perception(timeless_msgs::PerceptionSpec),
    /// A job finished: the references (or why not), and the seconds it took.
    References {
        /// The references, complete or the quick ones ([`Evaluate::quick_references`]).
        refs: Result<References, String>,
        /// Wall seconds of the job.
        seconds: f64,
    },
}

/// Work the plant hands to a thread, so evaluation never stalls the simulation.
pub struct Job(pub Box<dyn FnOnce() -> PlantIn + Send>);

/// A job computing references with `compute`, timed.
fn references_job(compute: impl FnOnce() -> timeless_core::Result<References> + Send + 'static) -> PlantOut {
    PlantOut::Job(Job(Box::new(move || {
        let start = std::time::Instant::now();
        let refs = compute().map_err(|e| e.to_string());
        PlantIn::References { refs, seconds: start.elapsed().as_secs_f64() }
    })))
}

impl std::fmt::Debug for Job {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Job")
    }
}

/// What the plant emits.
#[derive(Debug)]
pub enum PlantOut {
    /// `plant/state`.
    State(PlantState),
    /// `eval`.
    Eval(Eval),
    /// The reply to a spec query.
    Spec(QueryId<PlantSpec>, PlantSpec),
    /// Work for a thread.
    Job(Job),
}

/// One attempt of an episode.
#[derive(Debug)]
struct Attempt {
    episode: u64,
    attempt: u64,
    t: f64,
    /// Wall clock: node time at which the episode started.
    started_at: f64,
    /// Sim time: the due samples, the next to publish, the commands received and applied.
    due: Option<Vec<Due>>,
    next: usize,
    cmds: Vec<Option<Vec<f64>>>,
    applied: usize,
    /// Wall clock: the next state tick.
    next_tick: f64,
    done: bool,
}

/// The plant node's machine.
pub struct PlantMachine {
    sim: Box<dyn Simulator>,
    clock: ClockMode,
    seed: u64,
    spec: PlantSpec,
    /// The policies' evaluations and the task's references.
    evaluation: EvaluationCache,
    state_period: f64,
    seq: u64,
    gate: EpisodeGate,
    run: Option<Attempt>,
    early_schedule: Option<Schedule>,
    /// Wall clock: delivery-to-application delay of every command (seconds).
    pub delays: Vec<f64>,
    rejections: Rejections,
    shutdown: bool,
}

impl PlantMachine {
    /// A plant around `sim`, publishing its state at `state_rate` Hz in wall-clock mode, that
    /// evaluates policies with `evaluator` (`None`: it evaluates none).
    pub fn new(
        sim: Box<dyn Simulator>,
        evaluator: Option<Arc<dyn Evaluate>>,
        clock: ClockMode,
        seed: u64,
        state_rate: f64,
    ) -> Self {
        let spec = wire::spec_from_task(sim.spec(), sim.name(), clock);
        Self {
            sim,
            clock,
            seed,
            spec,
            evaluation: EvaluationCache::new(evaluator),
            state_period: 1.0 / state_rate,
            seq: 0,
            gate: EpisodeGate::new(),
            run: None,
            early_schedule: None,
            delays: Vec::new(),
            rejections: Rejections::default(),
            shutdown: false,
        }
    }

    fn header(&mut self, t: f64) -> Header {
        self.seq += 1;
        Header::new(self.seq, t)
    }

    fn state_msg(&mut self, index: Option<u64>) -> PlantState {
        let (episode, attempt, t) = self.run.as_ref().map_or((0, 0, 0.0), |r| (r.episode, r.attempt, r.t));
        PlantState {
            header: self.header(t),
            episode,
            attempt,
            index,
            t,
            x: self.sim.state().to_vec(),
            u: self.sim.control().to_vec(),
            xdot: self.sim.derivative(),
        }
    }

    fn start(&mut self, now: f64, ev: &EpisodeEvent, out: &mut Vec<PlantOut>) {
        match self.gate.start(ev.episode, ev.attempt, ev.policy_version) {
            StartVerdict::Same => return,
            StartVerdict::Foreign => {
                self.rejections.reject("Start", format_args!("foreign episode {}", ev.episode));
                return;
            }
            StartVerdict::Follow => {}
        }
        let x0 = seeds::initial_state(self.seed, ev.episode, &self.sim.spec().x0);
        self.sim.reset(&x0);
        self.run = Some(Attempt {
            episode: ev.episode,
            attempt: ev.attempt,
            t: 0.0,
            started_at: now,
            due: None,
            next: 0,
            cmds: Vec::new(),
            applied: 0,
            next_tick: now,
            done: false,
        });
        if let Some(s) = self.early_schedule.take() {
            if s.episode == ev.episode && s.attempt == ev.attempt {
                self.schedule(s, out);
            }
        }
    }

    fn schedule(&mut self, s: Schedule, out: &mut Vec<PlantOut>) {
        if self.clock != ClockMode::SimTime {
            return self.rejections.reject("schedule", format_args!("the plant runs on the wall clock"));
        }
        let Some(run) = &mut self.run else {
            self.early_schedule = Some(s);
            return;
        };
        if run.episode != s.episode || run.attempt != s.attempt {
            // Perception may have heard the Start first: keep the next attempt's schedule.
            if self.gate.current().is_some_and(|(e, _)| s.episode == e || s.episode == e + 1) {
                self.early_schedule = Some(s);
            } else {
                self.rejections.reject("schedule", format_args!("foreign episode {}", s.episode));
            }
            return;
        }
        if run.due.is_some() {
            return; // a re-send
        }
        let horizon = self.spec.horizon;
        if s.due.last().is_some_and(|d| d.deliver_at > horizon) {
            return self.rejections.reject("schedule", format_args!("delivers after T = {horizon}"));
        }
        run.cmds = vec![None; s.due.len()];
        run.due = Some(s.due);
        self.advance_lockstep(out);
    }

    fn command(&mut self, now: f64, cmd: Command, out: &mut Vec<PlantOut>) {
        let m = self.sim.m();
        if cmd.u.len() != m {
            return self.rejections.reject("command", format_args!("{} entries, m = {m}", cmd.u.len()));
        }
        if !self.gate.is_current(cmd.episode, cmd.attempt) || self.run.is_none() {
            return self.rejections.reject("command", format_args!("episode {} attempt {}", cmd.episode, cmd.attempt));
        }
        match self.clock {
            ClockMode::SimTime => {
                let run = self.run.as_mut().expect("checked");
                let slot = match (&run.due, cmd.obs_seq) {
                    (Some(due), Some(k)) => due[..run.next].binary_search_by_key(&k, |d| d.index).ok(),
                    _ => None,
                };
                match slot {
                    Some(j) if run.cmds[j].is_none() => {
                        run.cmds[j] = Some(cmd.u);
                        self.advance_lockstep(out);
                    }
                    Some(_) => {} // a re-send of a command already held
                    None => self.rejections.reject("command", format_args!("no sample {:?} is waiting", cmd.obs_seq)),
                }
            }
            ClockMode::WallClock => {
                let run = self.run.as_mut().expect("checked");
                if run.done {
                    return;
                }
                let t = (now - run.started_at).min(self.spec.horizon);
                if let Err(e) = self.sim.advance(t - run.t) {
                    tracing::error!("advancing the plant: {e}");
                }
                run.t = run.t.max(t);
                self.sim.set_control(&cmd.u);
                if cmd.obs_seq.is_some() {
                    self.delays.push(t - cmd.t);
                }
            }
        }
    }

    /// Sim time: publishes every sample whose commands are in, then the final state at T.
    fn advance_lockstep(&mut self, out: &mut Vec<PlantOut>) {
        loop {
            let Some(run) = &mut self.run else { return };
            let Some(due) = &run.due else { return };
            if run.done {
                return;
            }
            match lockstep_move(due, run.applied, run.next, self.spec.horizon, |k| run.cmds[k].is_some()) {
                LockstepMove::Wait => return,
                LockstepMove::Apply { at } => {
                    if let Err(e) = self.sim.advance(at - run.t) {
                        tracing::error!("advancing the plant: {e}");
                    }
                    run.t = run.t.max(at);
                    self.sim.set_control(run.cmds[run.applied].as_deref().expect("a command that is in"));
                    run.applied += 1;
                }
                LockstepMove::Sample { at } => {
                    if let Err(e) = self.sim.advance(at - run.t) {
                        tracing::error!("advancing the plant: {e}");
                    }
                    run.t = run.t.max(at);
                    if run.next < due.len() {
                        let index = due[run.next].index;
                        run.next += 1;
                        let msg = self.state_msg(Some(index));
                        out.push(PlantOut::State(msg));
                    } else {
                        run.done = true;
                        let msg = self.state_msg(None);
                        out.push(PlantOut::State(msg));
                        return;
                    }
                }
            }
        }
    }

    /// Sim time: the intervals [`Self::advance_lockstep`] will step by once the command it
    /// waits for is in (its moves on copies of the counters, up to the next command still
    /// missing), prepared while the sample travels to perception and the controller.
    fn prepare_next_round(&mut self) {
        let Some(run) = &self.run else { return };
        let Some(due) = &run.due else { return };
        let Some(awaited) = (run.applied..run.next).find(|&k| run.cmds[k].is_none()) else { return };
        if run.done {
            return;
        }
        let (mut t, mut applied, mut next) = (run.t, run.applied, run.next);
        let have = |k: usize| k == awaited || run.cmds[k].is_some();
        loop {
            match lockstep_move(due, applied, next, self.spec.horizon, have) {
                LockstepMove::Wait => return,
                LockstepMove::Apply { at } => {
                    self.sim.prepare(at - t);
                    t = t.max(at);
                    applied += 1;
                }
                LockstepMove::Sample { at } => {
                    self.sim.prepare(at - t);
                    t = t.max(at);
                    if next == due.len() {
                        return;
                    }
                    next += 1;
                }
            }
        }
    }

    fn tick(&mut self, now: f64, out: &mut Vec<PlantOut>) {
        let horizon = self.spec.horizon;
        let period = self.state_period;
        let Some(run) = &mut self.run else { return };
        if self.clock != ClockMode::WallClock || run.done || now < run.next_tick {
            return;
        }
        let t = (now - run.started_at).min(horizon);
        if let Err(e) = self.sim.advance(t - run.t) {
            tracing::error!("advancing the plant: {e}");
        }
        run.t = run.t.max(t);
        // Behind schedule (a scheduling hiccup): the next tick is a period from now, not a burst.
        run.next_tick = if run.next_tick + period > now { run.next_tick + period } else { now + period };
        run.done = t >= horizon;
        let msg = self.state_msg(None);
        out.push(PlantOut::State(msg));
    }

    fn policy(&mut self, msg: PolicyMsg, out: &mut Vec<PlantOut>) {
        if !self.gate.admits_version(msg.version) {
            return self.rejections.reject("policy", format_args!("version {} is not this run's", msg.version));
        }
        let law = match wire::law_from_msg(&msg, self.sim.n(), self.sim.m()) {
            Ok(law) => law,
            Err(e) => return self.rejections.reject("policy", format_args!("{e}")),
        };
        match self.evaluation.request(&msg, law) {
            Request::Cached => self.publish_eval(msg.version, out),
            Request::Score(score) => out.push(PlantOut::Job(Job(Box::new(move || {
                let (version, evaluation, latency) = score();
                PlantIn::Evaluated { version, evaluation, latency }
            })))),
            Request::Nothing => {}
        }
    }

    fn publish_eval(&mut self, version: u64, out: &mut Vec<PlantOut>) {
        if !self.evaluation.ready(version) {
            return;
        }
        let header = self.header(0.0);
        out.extend(self.evaluation.message(header, version).map(PlantOut::Eval));
    }

    /// References from a job; publishes the evaluations that waited for them.
    fn references_known(&mut self, refs: References, seconds: f64, out: &mut Vec<PlantOut>) {
        for v in self.evaluation.references_known(refs, seconds) {
            self.publish_eval(v, out);
        }
    }

    /// A plant that never evaluates (a fleet's robots other than 0): no references are
    /// computed and policies are ignored, so it spends no core on scoring.
    pub fn without_evaluation(mut self) -> Self {
        self.evaluation.disable();
        self
    }

    /// Declares, in its spec, the fleet robot this plant is.
    pub fn with_robot(mut self, robot: Option<u64>) -> Self {
        self.spec.robot = robot;
        self
    }

    /// The spec this plant answers with.
    pub fn spec(&self) -> &PlantSpec {
        &self.spec
    }
}

impl Machine for PlantMachine {
    type In = PlantIn;
    type Out = PlantOut;

    fn handle(&mut self, now: f64, event: Event<PlantIn>, out: &mut Vec<PlantOut>) {
        match event {
            Event::Start => {
                // The quick references first, so the first evaluation need not wait for the
                // slow ones (the (64, 8) task's best static gain: ≈ 20 s).
                if let Some(evaluator) = self.evaluation.evaluator() {
                    if evaluator.has_quick_references() {
                        let quick = evaluator.clone();
                        out.push(references_job(move || quick.quick_references()));
                    }
                    out.push(references_job(move || evaluator.references()));
                }
            }
            Event::Tick => self.tick(now, out),
            Event::Peer { .. } => {}
            Event::Input(input) => match input {
                PlantIn::Episode(ev) => match ev.kind {
                    EpisodeKind::Start => self.start(now, &ev, out),
                    EpisodeKind::Shutdown if self.gate.admits_shutdown(ev.episode) => self.shutdown = true,
                    EpisodeKind::Shutdown => {
                        self.rejections.reject("Shutdown", format_args!("foreign episode {}", ev.episode))
                    }
                    EpisodeKind::End => {}
                },
                PlantIn::Schedule(s) => self.schedule(s, out),
                PlantIn::Cmd(cmd) => self.command(now, cmd, out),
                PlantIn::Policy(p) => self.policy(p, out),
                PlantIn::Spec(q) => {
                    let spec = self.spec.clone();
                    out.push(PlantOut::Spec(q, spec));
                }
                PlantIn::Perception(spec) => self.evaluation.perception(&spec),
                PlantIn::Evaluated { version, evaluation, latency } => {
                    self.evaluation.evaluated(version, evaluation, latency);
                    self.publish_eval(version, out);
                }
                PlantIn::References { refs: Ok(refs), seconds } => self.references_known(refs, seconds, out),
                PlantIn::References { refs: Err(e), .. } => {
                    tracing::error!("computing the task's references failed: {e}")
                }
            },
        }
    }

    fn work_ahead(&mut self) {
        if self.clock == ClockMode::SimTime {
            self.prepare_next_round();
        }
    }

    fn deadline(&self) -> Option<f64> {
        match &self.run {
            Some(run) if self.clock == ClockMode::WallClock && !run.done => Some(run.next_tick),
            _ => None,
        }
    }

    fn finished(&self) -> bool {
        self.shutdown
    }

    fn rejected(&self) -> u64 {
        self.rejections.count()
    }
}

/// The lockstep's next move from its counters (`applied` commands in force, `next` sample due).
enum LockstepMove {
    /// Step to `at`, where the next command takes over.
    Apply { at: f64 },
    /// Step to `at`, the next sample's time (the horizon after the last), and publish it.
    Sample { at: f64 },
    /// A command delivered before the next sample is not in yet.
    Wait,
}

/// Every command delivered before the next sample first, in order, each once it is in (`have`);
/// then the sample, except after the last one while commands are still missing (they hold
/// past the horizon, and the run ends only with all of them).
fn lockstep_move(due: &[Due], applied: usize, next: usize, horizon: f64, have: impl Fn(usize) -> bool) -> LockstepMove {
    let target = due.get(next).map_or(horizon, |d| d.sample_at);
    if applied < next && due[applied].deliver_at <= target {
        return if have(applied) { LockstepMove::Apply { at: due[applied].deliver_at } } else { LockstepMove::Wait };
    }
    if next == due.len() && applied < next {
        return LockstepMove::Wait;
    }
    LockstepMove::Sample { at: target }
}
