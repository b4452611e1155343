//! Perception's state machine.
//!
//! Sim time: on Start it draws the attempt's whole schedule from its seeded stream and sends
//! it to the plant, which pushes each due sample; each sample becomes an observation; the
//! plant's final state ends the episode. Wall clock: it keeps the freshest plant state and
//! delivers it at each scheduled instant, `latency` later, until the plant reaches T.

use std::collections::VecDeque;

use rand::Rng;
use timeless_core::sim::intervals::IntervalDistribution;
use timeless_core::sim::latency::{draw_captures, DeliveryPolicy, LatencyDistribution};
use timeless_core::sim::schedule;
use timeless_core::sim::seeds::{self, Stream};
use timeless_msgs::{
    ClockMode, Due, EpisodeEvent, EpisodeKind, Header, Observation, PerceptionSpec, PlantState, Schedule,
};
use timeless_node::{EpisodeGate, Event, Machine, QueryId, Rejections, StartVerdict};

/// What perception reacts to.
#[derive(Debug, Clone, PartialEq)]
pub enum PerceptionIn {
    /// Start or Shutdown from the learner.
    Episode(EpisodeEvent),
    /// The plant's state or due sample, and how old it already was on arrival (wall clock:
    /// the transport's share of the latency, from the header's wall time; 0 in sim time).
    State(PlantState, f64),
    /// A `perception/spec` query.
    Spec(QueryId<PerceptionSpec>),
}

/// What perception emits.
#[derive(Debug, Clone, PartialEq)]
pub enum PerceptionOut {
    /// `perception/obs`.
    Obs(Observation),
    /// `perception/schedule` (sim time).
    Schedule(Schedule),
    /// `episode` End.
    End(EpisodeEvent),
    /// The reply to a spec query.
    Spec(QueryId<PerceptionSpec>, PerceptionSpec),
    /// `perception/info`: the spec again, at every Start.
    Info(PerceptionSpec),
}

#[derive(Debug)]
struct Attempt {
    episode: u64,
    attempt: u64,
    policy_version: u64,
    started_at: f64,
    /// Sim time: the schedule and the next due sample.
    due: Vec<Due>,
    next: usize,
    /// Wall clock: the next delivery, the freshest state (and when it was published, in node
    /// time), observations
    /// waiting out their latency, the drawn stream, the observation index.
    next_delivery: f64,
    latest: Option<(PlantState, f64)>,
    waiting: VecDeque<(f64, f64, Observation)>,
    rng: rand_chacha::ChaCha8Rng,
    index: u64,
    delivered: u64,
    ended: bool,
}

/// The perception node's machine.
pub struct PerceptionMachine {
    clock: ClockMode,
    intervals: IntervalDistribution,
    latency: f64,
    drop: f64,
    seed: u64,
    horizon: f64,
    dims: (usize, usize),
    pipeline: Option<(LatencyDistribution, DeliveryPolicy)>,
    obs_noise: f64,
    /// Frames `freshest` dropped because a newer one was ready first, over the run.
    pub stale_dropped: u64,
    gate: EpisodeGate,
    run: Option<Attempt>,
    seq: u64,
    rejections: Rejections,
    shutdown: bool,
}

/// Wall clock: an episode whose plant never reports ends this long after T.
const GIVE_UP_AFTER_T: f64 = 5.0;

impl PerceptionMachine {
    /// A perception for episodes of horizon T of a plant of dimensions `dims` = (n, m).
    pub fn new(
        clock: ClockMode,
        intervals: IntervalDistribution,
        latency: f64,
        drop: f64,
        seed: u64,
        horizon: f64,
        dims: (usize, usize),
    ) -> Self {
        Self {
            clock,
            intervals,
            latency,
            drop,
            seed,
            horizon,
            dims,
            pipeline: None,
            obs_noise: 0.0,
            stale_dropped: 0,
            gate: EpisodeGate::new(),
            run: None,
            seq: 0,
            rejections: Rejections::default(),
            shutdown: false,
        }
    }

    /// Adds N(0, σ²) measurement noise to every delivered state, from the seeded stream
    /// (seed, episode, observation index): in sim time the same noise as in process.
    pub fn with_observation_noise(mut self, sigma: f64) -> Self {
        self.obs_noise = sigma;
        self
    }

    /// Frames are captured on the interval schedule and each takes a draw of `latency` to
    /// process (a camera pipeline), delivered by `policy`; replaces the constant `latency`.
    pub fn with_pipeline(mut self, latency: LatencyDistribution, policy: DeliveryPolicy) -> Self {
        self.pipeline = Some((latency, policy));
        self
    }

    fn header(&mut self, t: f64) -> Header {
        self.seq += 1;
        Header::new(self.seq, t)
    }

    /// The attempt's schedule (core's, from the episode's schedule stream) and the frames
    /// `freshest` dropped from it.
    pub fn draw_schedule(&self, episode: u64) -> (Vec<Due>, u64) {
        let mut rng = seeds::rng(self.seed, Stream::Schedule, episode, 0);
        let (due, dropped) = match &self.pipeline {
            None => (schedule::draw(&self.intervals, self.horizon, self.latency, self.drop, &mut rng), 0),
            Some((latency, policy)) => {
                let captured = draw_captures(&self.intervals, latency, *policy, self.horizon, &mut rng);
                (captured.due, captured.dropped)
            }
        };
        let due = due.into_iter().map(|d| Due { index: d.index, sample_at: d.sample_at, deliver_at: d.deliver_at });
        (due.collect(), dropped)
    }

    fn start(&mut self, now: f64, ev: &EpisodeEvent, out: &mut Vec<PerceptionOut>) {
        match self.gate.start(ev.episode, ev.attempt, ev.policy_version) {
            StartVerdict::Same => return,
            StartVerdict::Foreign => {
                return self.rejections.reject("Start", format_args!("foreign episode {}", ev.episode))
            }
            StartVerdict::Follow => {}
        }
        out.push(PerceptionOut::Info(self.spec()));
        let due = if self.clock == ClockMode::SimTime {
            let (due, dropped) = self.draw_schedule(ev.episode);
            self.stale_dropped += dropped;
            due
        } else {
            Vec::new()
        };
        self.run = Some(Attempt {
            episode: ev.episode,
            attempt: ev.attempt,
            policy_version: ev.policy_version,
            started_at: now,
            due: due.clone(),
            next: 0,
            next_delivery: now,
            latest: None,
            waiting: VecDeque::new(),
            rng: seeds::rng(self.seed, Stream::Schedule, ev.episode, 0),
            index: 0,
            delivered: 0,
            ended: false,
        });
        if self.clock == ClockMode::SimTime {
            let header = self.header(0.0);
            out.push(PerceptionOut::Schedule(Schedule { header, episode: ev.episode, attempt: ev.attempt, due }));
        }
    }

    fn end(&mut self, out: &mut Vec<PerceptionOut>) {
        let header = self.header(self.horizon);
        let Some(run) = &mut self.run else { return };
        run.ended = true;
        out.push(PerceptionOut::End(EpisodeEvent {
            header,
            episode: run.episode,
            attempt: run.attempt,
            kind: EpisodeKind::End,
            policy_version: run.policy_version,
            samples: run.delivered,
        }));
    }

    fn state(&mut self, now: f64, state: PlantState, age: f64, out: &mut Vec<PerceptionOut>) {
        let (n, m) = self.dims;
        if state.x.len() != n || state.xdot.len() != n || state.u.len() != m {
            return self
                .rejections
                .reject("plant state", format_args!("dimensions ({}, {})", state.x.len(), state.u.len()));
        }
        let current = self.run.as_ref().is_some_and(|r| !r.ended) && self.gate.is_current(state.episode, state.attempt);
        if !current {
            // On the wall clock the plant publishes all the time: the end of this episode, or
            // the start of the next attempt before its Start reached perception, is normal
            // traffic, not a rejection.
            let nearby = self.gate.current().is_some_and(|(e, _)| state.episode == e || state.episode == e + 1);
            if !(self.clock == ClockMode::WallClock && nearby) {
                self.rejections
                    .reject("plant state", format_args!("episode {} attempt {}", state.episode, state.attempt));
            }
            return;
        }
        let run = self.run.as_mut().expect("checked");
        match (self.clock, state.index) {
            (ClockMode::SimTime, Some(k)) => {
                let Some(due) = run.due.get(run.next).copied().filter(|d| d.index == k) else {
                    return self.rejections.reject("plant sample", format_args!("{k} is not the next due sample"));
                };
                run.next += 1;
                run.delivered += 1;
                let mut x = state.x;
                seeds::add_observation_noise(&mut x, self.obs_noise, self.seed, run.episode, k);
                out.push(PerceptionOut::Obs(Observation {
                    header: Header::new(k, due.deliver_at),
                    episode: run.episode,
                    attempt: run.attempt,
                    t_capture: state.t,
                    t_delivered: due.deliver_at,
                    x,
                    u_applied: state.u,
                    xdot: state.xdot,
                }));
            }
            (ClockMode::SimTime, None) => {
                if run.next < run.due.len() {
                    return self
                        .rejections
                        .reject("final state", format_args!("{} samples still due", run.due.len() - run.next));
                }
                self.end(out);
            }
            (ClockMode::WallClock, _) => run.latest = Some((state, now - age.max(0.0))),
        }
    }

    fn tick(&mut self, now: f64, out: &mut Vec<PerceptionOut>) {
        let (horizon, latency, drop) = (self.horizon, self.latency, self.drop);
        let Some(run) = &mut self.run else { return };
        if self.clock != ClockMode::WallClock || run.ended {
            return;
        }
        let release = |obs: (f64, f64, Observation), out: &mut Vec<PerceptionOut>| {
            // Its age: the plant-to-capture share, then the time it was in processing.
            let (_, captured_at, mut obs) = obs;
            obs.t_delivered += now - captured_at;
            out.push(PerceptionOut::Obs(obs));
        };
        match &self.pipeline {
            // FIFO (and the constant latency): in capture order, once it and every frame
            // before it are ready.
            None | Some((_, DeliveryPolicy::Fifo)) => {
                while run.waiting.front().is_some_and(|(at, _, _)| *at <= now) {
                    release(run.waiting.pop_front().expect("checked"), out);
                }
            }
            // Freshest: the newest ready frame; every older one still processing is dropped.
            Some((_, DeliveryPolicy::Freshest)) => {
                if let Some(newest) = run.waiting.iter().rposition(|(at, _, _)| *at <= now) {
                    self.stale_dropped += newest as u64;
                    run.waiting.drain(..newest);
                    release(run.waiting.pop_front().expect("found"), out);
                }
            }
        }
        if now < run.next_delivery {
            return;
        }
        let interval = self.intervals.sample(&mut run.rng);
        // Behind schedule (a scheduling hiccup): deliver now, then go on from now, so one
        // state is never delivered twice in a burst.
        run.next_delivery =
            if run.next_delivery + interval > now { run.next_delivery + interval } else { now + interval };
        let ended = match &run.latest {
            Some((state, _)) if state.t >= horizon => run.waiting.is_empty(),
            Some((state, received)) => {
                let dropped = drop > 0.0 && run.rng.random::<f64>() < drop;
                if !dropped {
                    let mut x = state.x.clone();
                    seeds::add_observation_noise(&mut x, self.obs_noise, self.seed, run.episode, run.index);
                    let obs = Observation {
                        header: Header::new(run.index, state.t),
                        episode: run.episode,
                        attempt: run.attempt,
                        t_capture: state.t,
                        t_delivered: state.t + (now - received),
                        x,
                        u_applied: state.u.clone(),
                        xdot: state.xdot.clone(),
                    };
                    run.delivered += 1;
                    let processing = match &self.pipeline {
                        Some((dist, _)) => dist.sample(&mut run.rng),
                        None => latency,
                    };
                    if processing > 0.0 {
                        run.waiting.push_back((now + processing, now, obs));
                    } else {
                        out.push(PerceptionOut::Obs(obs));
                    }
                }
                run.index += 1;
                false
            }
            None if now - run.started_at > horizon + GIVE_UP_AFTER_T => {
                tracing::error!(episode = run.episode, "the plant never reported this episode");
                true
            }
            None => false,
        };
        if ended {
            self.end(out);
        }
    }
}

impl PerceptionMachine {
    /// What perception answers on `perception/spec`.
    pub fn spec(&self) -> PerceptionSpec {
        let d = &self.intervals;
        PerceptionSpec {
            header: Header::new(0, 0.0),
            intervals: d.kind.to_string(),
            dt: d.dt,
            err: d.err,
            jitter: d.jitter,
            latency: self.latency,
            drop: self.drop,
            latency_dist: self.pipeline.as_ref().map(|(l, _)| l.name()),
            delivery: self.pipeline.as_ref().map(|(_, p)| format!("{p:?}").to_lowercase()),
            obs_noise: (self.obs_noise > 0.0).then_some(self.obs_noise),
        }
    }
}

impl Machine for PerceptionMachine {
    type In = PerceptionIn;
    type Out = PerceptionOut;

    fn handle(&mut self, now: f64, event: Event<PerceptionIn>, out: &mut Vec<PerceptionOut>) {
        match event {
            Event::Input(PerceptionIn::Episode(ev)) => match ev.kind {
                EpisodeKind::Start => self.start(now, &ev, out),
                EpisodeKind::Shutdown if self.gate.admits_shutdown(ev.episode) => self.shutdown = true,
                EpisodeKind::Shutdown => {
                    self.rejections.reject("Shutdown", format_args!("foreign episode {}", ev.episode))
                }
                EpisodeKind::End => {}
            },
            Event::Input(PerceptionIn::State(s, age)) => self.state(now, s, age, out),
            Event::Input(PerceptionIn::Spec(q)) => out.push(PerceptionOut::Spec(q, self.spec())),
            Event::Tick => self.tick(now, out),
            Event::Start | Event::Peer { .. } => {}
        }
    }

    fn deadline(&self) -> Option<f64> {
        let run = self.run.as_ref().filter(|r| self.clock == ClockMode::WallClock && !r.ended)?;
        let next_ready = run.waiting.iter().map(|(at, _, _)| *at).fold(f64::INFINITY, f64::min);
        Some(next_ready.min(run.next_delivery))
    }

    fn finished(&self) -> bool {
        self.shutdown
    }

    fn rejected(&self) -> u64 {
        self.rejections.count()
    }
}
