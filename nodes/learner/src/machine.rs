//! The learner's state machine: Algorithm 1 over the stack, with retries.
//!
//! Per episode: publish the policy, then Start(episode, attempt); collect observations and
//! commands of that attempt until perception's End and every sample it counted; fit the model
//! and train (inline); publish the next policy; wait for the plant's evaluation; checkpoint.
//! If the attempt stalls (no progress for `retry_after`), or a node it needs goes away, the
//! episode is started again as a new attempt: every random stream depends on the episode only,
//! so in sim time a retried episode collects exactly what the first attempt would have.

use std::collections::{BTreeMap, BTreeSet, HashMap};

use timeless_core::learner::{Learner, Method};
use timeless_core::model::Transition;
use timeless_core::sim::environment::Sample;
use timeless_msgs::{ClockMode, Command, EpisodeEvent, EpisodeKind, Eval, Header, Observation, PolicyMsg, RunPosition};
use timeless_node::{wire, Event, Machine, QueryId, Rejections};
use timeless_record::{EpisodeResult, IntervalStats, References};

/// What the learner reacts to.
#[derive(Debug, Clone, PartialEq)]
pub enum LearnerIn {
    /// What fleet robot `i`'s nodes publish (robot 0: the stack's one robot without a fleet).
    Robot(u64, RobotIn),
    /// The plant's evaluation of a policy.
    Eval(Eval),
    /// A `learner/position` query.
    Position(QueryId<RunPosition>),
}

/// What one robot's nodes publish that the learner collects.
#[derive(Debug, Clone, PartialEq)]
pub enum RobotIn {
    /// An observation.
    Obs(Observation),
    /// A command.
    Cmd(Command),
    /// An episode event (perception's End).
    Episode(EpisodeEvent),
}

/// An episode done: what the checkpoint, eval.csv and results.json need.
#[derive(Debug)]
pub struct Completed {
    /// The row.
    pub row: EpisodeResult,
    /// The transitions this episode added to the buffer.
    pub transitions: Vec<Transition>,
    /// The published policy version.
    pub version: u64,
    /// The learner after this episode (policy, optimiser, model, RNG).
    pub snapshot: timeless_core::learner::LearnerSnapshot,
    /// The plant's references.
    pub references: References,
    /// The seconds the plant took to compute them.
    pub references_seconds: Option<f64>,
}

/// What the learner emits.
#[derive(Debug)]
pub enum LearnerOut {
    /// `learner/policy`.
    Policy(PolicyMsg),
    /// `episode` Start or Shutdown, to every robot.
    Episode(EpisodeEvent),
    /// The reply to a position query.
    Position(QueryId<RunPosition>, RunPosition),
    /// An episode is done: checkpoint it and report it.
    Completed(Box<Completed>),
    /// `learner/report`.
    Report(timeless_msgs::LearnerReport),
}

#[derive(Debug, Default)]
struct Collection {
    obs: BTreeMap<u64, Observation>,
    cmds: HashMap<u64, Command>,
    samples: Option<u64>,
    started_at: f64,
    ended_at: f64,
    last_progress: f64,
    /// Wall clock: after End, commands still in flight get this long.
    grace_until: Option<f64>,
    /// Wall clock: the grace has passed; train on what arrived.
    graced: bool,
}

impl Collection {
    /// Perception's End and every sample it counted (with its command) are in.
    fn all_in(&self) -> bool {
        self.samples.is_some_and(|s| (self.obs.len() as u64) >= s && self.obs.keys().all(|k| self.cmds.contains_key(k)))
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    WaitingForNodes,
    Collecting,
    WaitingEval { last_publish: f64 },
    Done,
}

/// The nodes an episode needs, of each robot.
pub const NEEDED: [&str; 3] = timeless_msgs::ROBOT_NODES;
/// Wall clock: how long after End commands may still arrive.
const COMMAND_GRACE: f64 = 0.2;
/// How often a policy is re-sent while its evaluation is awaited.
const EVAL_RESEND: f64 = 2.0;
/// Attempts of one episode before the run fails.
pub const MAX_ATTEMPTS: u64 = 25;

/// The learner node's machine.
pub struct LearnerMachine {
    learner: Learner,
    clock: ClockMode,
    episodes: u64,
    retry_after: f64,
    /// The episode running (or next), and the version of the policy it runs with.
    pub episode: u64,
    version: u64,
    attempt: u64,
    attempts: u64,
    phase: Phase,
    up: BTreeSet<String>,
    interrupted: bool,
    /// The fleet's size (`None`: one robot, nodes named without `robot/<i>/`).
    robots: Option<u64>,
    /// Every robot's needed nodes, as their liveliness names them.
    needed: Vec<String>,
    /// One collection per robot, merged in robot order.
    collections: Vec<Collection>,
    /// When the first episode started (for each row's wall_seconds).
    first_start: Option<f64>,
    train_seconds: f64,
    pending: Option<(EpisodeResult, Vec<Transition>)>,
    first_wait: Vec<String>,
    seq: u64,
    rejections: Rejections,
    /// Why the run failed, if it did.
    pub failure: Option<String>,
}

impl LearnerMachine {
    /// A learner resuming after `episodes_done` episodes and policy `version`; attempts are
    /// numbered from `attempt_base` (unique per process, so a restarted learner's never clash).
    pub fn new(
        learner: Learner,
        clock: ClockMode,
        episodes: u64,
        version: u64,
        retry_after: f64,
        attempt_base: u64,
    ) -> Self {
        let episode = learner.episodes() as u64;
        Self {
            learner,
            clock,
            episodes,
            retry_after,
            episode,
            version,
            attempt: attempt_base,
            attempts: 0,
            phase: Phase::WaitingForNodes,
            up: BTreeSet::new(),
            interrupted: false,
            robots: None,
            needed: NEEDED.iter().map(|n| n.to_string()).collect(),
            collections: vec![Collection::default()],
            first_start: None,
            train_seconds: 0.0,
            pending: None,
            first_wait: Vec::new(),
            seq: 0,
            rejections: Rejections::default(),
            failure: None,
        }
    }

    /// Learns from a fleet of `robots`: it waits for each robot's nodes, starts every episode on
    /// all of them, and trains once on all of their samples.
    pub fn with_fleet(mut self, robots: u64) -> Self {
        self.robots = Some(robots);
        self.needed =
            (0..robots).flat_map(|i| NEEDED.iter().map(move |n| timeless_msgs::Keys::robot_node(Some(i), n))).collect();
        self.collections = (0..robots).map(|_| Collection::default()).collect();
        self
    }

    /// The name of robot 0's plant (the one that evaluates).
    fn evaluating_plant(&self) -> String {
        timeless_msgs::Keys::robot_node(self.robots.map(|_| 0), "plant")
    }

    /// The learner inside (for the checkpoint).
    pub fn learner(&self) -> &Learner {
        &self.learner
    }

    fn header(&mut self, t: f64) -> Header {
        self.seq += 1;
        Header::new(self.seq, t)
    }

    /// (n, m) of the plant, as the learner's policy has them.
    fn dims(&self) -> (usize, usize) {
        (self.learner.policy().n_inputs(), self.learner.policy().n_outputs())
    }

    fn fits(&self, o: &Observation) -> bool {
        let (n, m) = self.dims();
        o.x.len() == n && o.xdot.len() == n && o.u_applied.len() == m
    }

    fn all_up(&self) -> bool {
        self.needed.iter().all(|n| self.up.contains(n))
    }

    /// Waits, before the first episode, also for these nodes (e.g. viz, so it records everything).
    pub fn also_wait_for(&mut self, nodes: &[String]) {
        self.first_wait = nodes.iter().filter(|n| !self.needed.contains(n)).cloned().collect();
    }

    fn ready_to_start(&self) -> bool {
        self.all_up() && self.first_wait.iter().all(|n| self.up.contains(n))
    }

    fn publish_policy(&mut self, out: &mut Vec<LearnerOut>) {
        let header = self.header(0.0);
        out.push(LearnerOut::Policy(wire::policy_msg(header, self.version, &self.learner)));
    }

    /// Publishes the policy, then Start of a new attempt of the current episode.
    fn begin(&mut self, now: f64, out: &mut Vec<LearnerOut>) {
        if self.episode >= self.episodes {
            return self.finish(out);
        }
        self.attempts += 1;
        if self.attempts > MAX_ATTEMPTS {
            self.failure = Some(format!("episode {} failed {MAX_ATTEMPTS} attempts", self.episode));
            self.phase = Phase::Done;
            return;
        }
        self.attempt += 1;
        self.publish_policy(out);
        let header = self.header(0.0);
        out.push(LearnerOut::Episode(EpisodeEvent {
            header,
            episode: self.episode,
            attempt: self.attempt,
            kind: EpisodeKind::Start,
            policy_version: self.version,
            samples: 0,
        }));
        self.first_start.get_or_insert(now);
        let fresh = || Collection { started_at: now, last_progress: now, ..Default::default() };
        self.collections = self.collections.iter().map(|_| fresh()).collect();
        self.interrupted = false;
        self.phase = Phase::Collecting;
    }

    fn retry(&mut self, now: f64, why: &str, out: &mut Vec<LearnerOut>) {
        if self.phase == Phase::Collecting {
            // Where each robot's collection stood: which robot, or which of its nodes, stalled.
            let stood: Vec<String> = self
                .collections
                .iter()
                .map(|c| format!("{} obs, {} cmds, End {:?}", c.obs.len(), c.cmds.len(), c.samples))
                .collect();
            tracing::warn!(episode = self.episode, "collected so far, per robot: {}", stood.join("; "));
        }
        tracing::warn!(episode = self.episode, attempt = self.attempts, "{why}: retrying the episode");
        self.begin(now, out);
    }

    fn finish(&mut self, out: &mut Vec<LearnerOut>) {
        let header = self.header(0.0);
        out.push(LearnerOut::Episode(EpisodeEvent {
            header,
            episode: self.episodes,
            attempt: self.attempt,
            kind: EpisodeKind::Shutdown,
            policy_version: self.version,
            samples: 0,
        }));
        self.phase = Phase::Done;
    }

    fn current(&self, episode: u64, attempt: u64) -> bool {
        self.phase == Phase::Collecting && episode == self.episode && attempt == self.attempt
    }

    /// Trains on the attempt once every robot's End and every sample it counted are in. On
    /// the wall clock, once the grace after a robot's End has passed, it takes what arrived (a
    /// message lost in transport is a sample lost, as on a robot); in sim time it waits, and a
    /// loss ends in a retry.
    fn complete_if_ready(&mut self, now: f64, out: &mut Vec<LearnerOut>) {
        let wall = self.clock == ClockMode::WallClock;
        if !self.collections.iter().all(|c| c.samples.is_some() && (c.all_in() || (c.graced && wall))) {
            return;
        }
        if self.collections.iter().any(|c| c.obs.len() < 2) {
            return self.retry(now, "fewer than two observations arrived", out);
        }
        // The machine's own compute, timed like the learner's phases (not the run's clock).
        let prepared = std::time::Instant::now();
        let config = self.learner.config();
        let (mut merged, mut hs, mut samples) = (Vec::new(), Vec::new(), 0u64);
        for (robot, c) in self.collections.iter().enumerate() {
            if !c.all_in() {
                let missing = c.obs.keys().filter(|k| !c.cmds.contains_key(k)).count();
                tracing::warn!(
                    episode = self.episode,
                    robot,
                    "{} of {} observations and {missing} of their commands never arrived; training on the rest",
                    c.samples.unwrap_or(0).saturating_sub(c.obs.len() as u64),
                    c.samples.unwrap_or(0),
                );
            }
            samples += c.obs.len() as u64;
            let obs: Vec<&Observation> = c.obs.values().collect();
            let periodic = &self.learner.task().cost.periodic;
            merged.extend(transitions(&obs, &c.cmds, config.method, config.derivatives, periodic));
            hs.extend(obs.windows(2).map(|w| w[1].t_delivered - w[0].t_delivered));
        }
        let started_at = self.collections[0].started_at;
        let ended_at = self.collections.iter().map(|c| c.ended_at).fold(started_at, f64::max);
        let row = EpisodeResult {
            samples: Some(samples),
            intervals: Some(IntervalStats::of(&hs)),
            collect_seconds: Some(ended_at - started_at),
            attempts: Some(self.attempts),
            ..EpisodeResult::new(self.episode)
        };
        let transitions = merged;
        let model_error = self.learner.prediction_error(&transitions);
        let row = EpisodeResult { model_spread: self.learner.model_spread(&transitions), ..row };
        let observed = self.learner.observe(transitions.clone());
        let prepare = prepared.elapsed().as_secs_f64();
        match observed.and_then(|()| self.learner.train()) {
            Ok(seconds) => self.train_seconds = seconds,
            Err(e) => {
                self.failure = Some(format!("episode {}: training failed: {e}", self.episode));
                self.phase = Phase::Done;
                return;
            }
        }
        let phases = timeless_msgs::TrainPhases { prepare, ..self.learner.last_phases() };
        let row = EpisodeResult { phases: Some(phases), ..row };
        self.learner.finish_episode();
        self.version += 1;
        let header = self.header(0.0);
        out.push(LearnerOut::Report(timeless_msgs::LearnerReport {
            header,
            episode: self.episode,
            policy_version: self.version,
            model_error,
            train_seconds: self.train_seconds,
            model_spread: row.model_spread,
            phases: Some(phases),
        }));
        self.pending = Some((row, transitions));
        self.publish_policy(out);
        self.phase = Phase::WaitingEval { last_publish: now };
    }

    /// The latest progress of any robot's collection.
    fn last_progress(&self) -> f64 {
        self.collections.iter().map(|c| c.last_progress).fold(f64::NEG_INFINITY, f64::max)
    }

    /// An input of robot `robot` (0 for a stack's one robot).
    fn robot_input(&mut self, now: f64, robot: usize, input: RobotIn, out: &mut Vec<LearnerOut>) {
        let wall = self.clock == ClockMode::WallClock;
        if robot >= self.collections.len() {
            return self.rejections.reject("input", format_args!("robot {robot} is not in the fleet"));
        }
        match input {
            RobotIn::Obs(o) if self.current(o.episode, o.attempt) && !self.fits(&o) => {
                self.rejections.reject("observation", format_args!("dimensions ({}, {})", o.x.len(), o.u_applied.len()))
            }
            RobotIn::Cmd(c) if self.current(c.episode, c.attempt) && c.u.len() != self.dims().1 => {
                self.rejections.reject("command", format_args!("{} entries", c.u.len()))
            }
            RobotIn::Obs(o) if self.current(o.episode, o.attempt) => {
                let c = &mut self.collections[robot];
                c.obs.entry(o.header.seq).or_insert(o);
                c.last_progress = now;
                self.complete_if_ready(now, out);
            }
            RobotIn::Cmd(cmd) if self.current(cmd.episode, cmd.attempt) && cmd.obs_seq.is_some() => {
                let c = &mut self.collections[robot];
                c.cmds.entry(cmd.obs_seq.expect("checked")).or_insert(cmd);
                c.last_progress = now;
                self.complete_if_ready(now, out);
            }
            RobotIn::Episode(e) if e.kind == EpisodeKind::End && self.current(e.episode, e.attempt) => {
                let c = &mut self.collections[robot];
                if c.samples.is_none() {
                    c.samples = Some(e.samples);
                    c.ended_at = now;
                    c.last_progress = now;
                    if wall {
                        c.grace_until = Some(now + COMMAND_GRACE);
                    }
                }
                self.complete_if_ready(now, out);
            }
            RobotIn::Episode(e) if e.kind == EpisodeKind::End => {
                self.rejections.reject("End", format_args!("episode {} attempt {}", e.episode, e.attempt))
            }
            RobotIn::Episode(_) => {} // our own Start and Shutdown come back
            RobotIn::Obs(o) => {
                self.rejections.reject("observation", format_args!("episode {} attempt {}", o.episode, o.attempt))
            }
            RobotIn::Cmd(c) if c.obs_seq.is_none() => {} // the watchdog's safe command: no sample
            RobotIn::Cmd(c) => {
                self.rejections.reject("command", format_args!("episode {} attempt {}", c.episode, c.attempt))
            }
        }
    }

    /// A `learner/position` query: where the run is.
    fn position(&mut self, q: QueryId<RunPosition>, out: &mut Vec<LearnerOut>) {
        let header = self.header(0.0);
        let pos = RunPosition { header, episode: self.episode, attempt: self.attempt, policy_version: self.version };
        out.push(LearnerOut::Position(q, pos));
    }

    fn evaluated(&mut self, now: f64, eval: Eval, out: &mut Vec<LearnerOut>) {
        if !matches!(self.phase, Phase::WaitingEval { .. }) || eval.policy_version != self.version {
            return; // an evaluation another learner incarnation asked for, or a re-send
        }
        let Some((mut row, transitions)) = self.pending.take() else { return };
        row.wall_seconds = self.first_start.map(|t| now - t);
        let (references, latency) = wire::eval_scores(&eval);
        row.eval_cost = eval.eval_cost;
        row.max_deviation = eval.max_deviation;
        row.success_rate = eval.success_rate;
        row.latency = latency;
        row.train_seconds = self.train_seconds;
        row.policy_steps = self.learner.last_tally();
        row.ridge_lambda = self.learner.ridge_lambda();
        row.model_fit = self.learner.flow_fit();
        let snapshot = self.learner.snapshot();
        let version = self.version;
        let references_seconds = eval.references_seconds;
        out.push(LearnerOut::Completed(Box::new(Completed {
            row,
            transitions,
            version,
            snapshot,
            references,
            references_seconds,
        })));
        self.episode += 1;
        self.attempts = 0;
        self.begin(now, out);
    }
}

/// Consecutive observations (and the commands that answered them) as transitions, by core's
/// one construction.
pub fn transitions(
    obs: &[&Observation],
    cmds: &HashMap<u64, Command>,
    method: Method,
    derivatives: timeless_core::learner::Derivatives,
    periodic: &[bool],
) -> Vec<Transition> {
    let samples: Vec<Sample> = obs
        .iter()
        .map(|o| Sample {
            measured: None,
            index: o.header.seq,
            t: o.t_capture,
            x: o.x.clone(),
            u_applied: o.u_applied.clone(),
            xdot: o.xdot.clone(),
            command: cmds.get(&o.header.seq).map(|c| c.u.clone()),
        })
        .collect();
    timeless_core::learner::transitions_with(&samples, method, derivatives, periodic)
}

impl Machine for LearnerMachine {
    type In = LearnerIn;
    type Out = LearnerOut;

    fn handle(&mut self, now: f64, event: Event<LearnerIn>, out: &mut Vec<LearnerOut>) {
        match event {
            Event::Start => {
                if self.episode >= self.episodes {
                    self.finish(out);
                }
            }
            Event::Peer { node, up } => {
                if !self.needed.contains(&node) {
                    if self.first_wait.contains(&node) {
                        if up {
                            self.up.insert(node);
                        }
                        if self.phase == Phase::WaitingForNodes && self.ready_to_start() {
                            self.begin(now, out);
                        }
                    }
                    return;
                }
                if up {
                    self.up.insert(node.clone());
                } else {
                    self.up.remove(&node);
                    tracing::warn!(node, "lost");
                }
                match self.phase {
                    Phase::WaitingForNodes if self.ready_to_start() => self.begin(now, out),
                    Phase::Collecting if !up => self.interrupted = true,
                    Phase::Collecting if self.interrupted && self.all_up() => {
                        self.retry(now, &format!("{node} is back"), out)
                    }
                    // A plant that restarted lost the evaluation it was working on: ask again.
                    Phase::WaitingEval { .. } if up && node == self.evaluating_plant() => {
                        self.publish_policy(out);
                        self.phase = Phase::WaitingEval { last_publish: now };
                    }
                    _ => {}
                }
            }
            Event::Tick => match self.phase {
                Phase::Collecting if self.collections.iter().any(|c| c.grace_until.is_some_and(|g| now >= g)) => {
                    // Past the grace: train now on whatever arrived (never wait on it again).
                    for c in self.collections.iter_mut().filter(|c| c.grace_until.is_some_and(|g| now >= g)) {
                        c.grace_until = None;
                        c.graced = true;
                    }
                    self.complete_if_ready(now, out);
                }
                Phase::Collecting if !self.interrupted && now >= self.last_progress() + self.retry_after => {
                    let why = format!("no progress for {:.1} s", now - self.last_progress());
                    self.retry(now, &why, out)
                }
                Phase::WaitingEval { last_publish } if now >= last_publish + EVAL_RESEND => {
                    self.publish_policy(out);
                    self.phase = Phase::WaitingEval { last_publish: now };
                }
                _ => {}
            },
            Event::Input(LearnerIn::Robot(robot, input)) => {
                self.robot_input(now, usize::try_from(robot).unwrap_or(usize::MAX), input, out)
            }
            Event::Input(LearnerIn::Eval(e)) => self.evaluated(now, e, out),
            Event::Input(LearnerIn::Position(q)) => self.position(q, out),
        }
    }

    fn deadline(&self) -> Option<f64> {
        match self.phase {
            Phase::Collecting => {
                // While a needed node is away, only its return (a Peer event) moves things on.
                let stall = (!self.interrupted).then_some(self.last_progress() + self.retry_after);
                let grace = self.collections.iter().filter_map(|c| c.grace_until).reduce(f64::min);
                match (grace, stall) {
                    (Some(g), Some(s)) => Some(g.min(s)),
                    (g, s) => g.or(s),
                }
            }
            Phase::WaitingEval { last_publish } => Some(last_publish + EVAL_RESEND),
            Phase::WaitingForNodes | Phase::Done => None,
        }
    }

    fn finished(&self) -> bool {
        self.phase == Phase::Done
    }

    fn rejected(&self) -> u64 {
        self.rejections.count()
    }
}
