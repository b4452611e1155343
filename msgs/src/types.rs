//! The message types. Field names are the wire format: change them only with SCHEMA_VERSION.

use std::time::{SystemTime, UNIX_EPOCH};

use serde::{Deserialize, Serialize};

use crate::error::DecodeError;

/// The wire schema version this build speaks.
pub const SCHEMA_VERSION: u16 = 3;

/// What every message carries.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// Wire schema version.
    pub schema: u16,
    /// Per-publisher sequence number.
    pub seq: u64,
    /// The source's sim time (seconds since the episode started).
    pub sim_time: f64,
    /// The source's wall time (nanoseconds since the Unix epoch).
    pub wall_time_ns: u64,
}

impl Header {
    /// A header stamped with the current wall time.
    pub fn new(seq: u64, sim_time: f64) -> Self {
        let wall_time_ns = SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64);
        Self { schema: SCHEMA_VERSION, seq, sim_time, wall_time_ns }
    }
}

/// A message with a header and invariants checked on decode.
pub trait Message {
    /// The header.
    fn header(&self) -> &Header;
    /// Checks the invariants decoding cannot (finiteness, shapes).
    fn validate(&self) -> Result<(), DecodeError> {
        Ok(())
    }
}

fn finite(field: &'static str, values: &[f64]) -> Result<(), DecodeError> {
    if values.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(DecodeError::NonFinite(field))
    }
}

macro_rules! message {
    ($t:ty) => {
        impl Message for $t {
            fn header(&self) -> &Header {
                &self.header
            }
        }
    };
    ($t:ty, |$s:ident| $body:block) => {
        impl Message for $t {
            fn header(&self) -> &Header {
                &self.header
            }
            fn validate(&$s) -> Result<(), DecodeError> $body
        }
    };
}

/// `plant/state`: the plant at time t. Wall clock: published at the state rate; sim time: one
/// per due sample of perception's schedule (`index`), then one final state at T (`index: None`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlantState {
    /// Header.
    pub header: Header,
    /// Episode index.
    pub episode: u64,
    /// The episode attempt (a retried episode has a new one).
    pub attempt: u64,
    /// Sim time: the schedule index this sample answers; `None` for periodic and final states.
    pub index: Option<u64>,
    /// Episode time.
    pub t: f64,
    /// State.
    pub x: Vec<f64>,
    /// Control being applied.
    pub u: Vec<f64>,
    /// State derivative f(x, u).
    pub xdot: Vec<f64>,
}
message!(PlantState, |self| {
    finite("t", &[self.t])?;
    finite("x", &self.x)?;
    finite("u", &self.u)?;
    finite("xdot", &self.xdot)
});

/// `perception/obs`: a plant sample delivered after a latency.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Observation {
    /// Header (seq is the observation index within the episode).
    pub header: Header,
    /// Episode index.
    pub episode: u64,
    /// The episode attempt.
    pub attempt: u64,
    /// When the plant was sampled (the frame was captured), in episode time.
    #[serde(alias = "t_sample")]
    pub t_capture: f64,
    /// State at t_capture.
    pub x: Vec<f64>,
    /// Control in effect at t_capture.
    pub u_applied: Vec<f64>,
    /// State derivative at t_capture.
    pub xdot: Vec<f64>,
    /// When perception delivered it, in episode time (wall clock: t_capture plus the age
    /// perception measured on its own clock).
    pub t_delivered: f64,
}
message!(Observation, |self| {
    finite("t_capture", &[self.t_capture])?;
    finite("t_delivered", &[self.t_delivered])?;
    if self.t_delivered < self.t_capture {
        return Err(DecodeError::Malformed("t_delivered is before t_capture".into()));
    }
    finite("x", &self.x)?;
    finite("u_applied", &self.u_applied)?;
    finite("xdot", &self.xdot)
});

impl Observation {
    /// The observation's age when delivered, t_delivered − t_capture.
    pub fn latency(&self) -> f64 {
        self.t_delivered - self.t_capture
    }
}

/// `controller/cmd`: the control to hold from time t on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Command {
    /// Header.
    pub header: Header,
    /// Episode index.
    pub episode: u64,
    /// The episode attempt.
    pub attempt: u64,
    /// The observation this answers (its header.seq); `None` for a watchdog command.
    pub obs_seq: Option<u64>,
    /// Sim time from which the command holds.
    pub t: f64,
    /// The control.
    pub u: Vec<f64>,
    /// Version of the policy that computed it.
    pub policy_version: u64,
}
message!(Command, |self| {
    finite("t", &[self.t])?;
    finite("u", &self.u)
});

/// The policy families on the wire.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum PolicyKind {
    /// u = Kx (+ k0): params K column-major (m×n), then k0 if biased.
    Linear {
        /// State dimension.
        n: usize,
        /// Control dimension.
        m: usize,
        /// Whether k0 follows K.
        bias: bool,
    },
    /// u = W2 tanh(W1 x + b1) + b2: params W1, b1, W2, b2, each column-major; with a
    /// `horizon` T, time is an input, u = W2 tanh(W1 x + w_t·t/T + b1) + b2, and w_t follows b2.
    Mlp {
        /// State dimension.
        n: usize,
        /// Control dimension.
        m: usize,
        /// Hidden width.
        hidden: usize,
        /// T, when t/T is an input (absent otherwise).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        horizon: Option<f64>,
    },
    /// u = K(t)x, K linear between knots: params are the gains at each knot, concatenated.
    TimeVaryingLinear {
        /// State dimension.
        n: usize,
        /// Control dimension.
        m: usize,
        /// Knot times, increasing.
        knots: Vec<f64>,
    },
}

impl PolicyKind {
    /// The number of parameters this kind needs.
    pub fn n_params(&self) -> usize {
        match self {
            Self::Linear { n, m, bias } => m * n + if *bias { *m } else { 0 },
            Self::Mlp { n, m, hidden, horizon } => {
                hidden * n + hidden + m * hidden + m + if horizon.is_some() { *hidden } else { 0 }
            }
            Self::TimeVaryingLinear { n, m, knots } => knots.len() * m * n,
        }
    }
}

/// A learned continuous-time model ẋ = Wx·x + Wu·u + w0, published with the policy it was
/// trained with so a controller can predict the state past a stale observation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LinearModelMsg {
    /// State dimension.
    pub n: usize,
    /// Control dimension.
    pub m: usize,
    /// Wx, column-major n×n.
    pub wx: Vec<f64>,
    /// Wu, column-major n×m.
    pub wu: Vec<f64>,
    /// w0 (n).
    pub bias: Vec<f64>,
}

/// `learner/policy`: a versioned policy, swapped atomically by the controller.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicyMsg {
    /// Header.
    pub header: Header,
    /// Monotonic version (0 is the initial policy).
    pub version: u64,
    /// The family and shape.
    pub kind: PolicyKind,
    /// Flat parameters.
    pub params: Vec<f64>,
    /// Standard deviation of the exploration noise the controller adds.
    pub exploration_std: f64,
    /// The continuous-time model the policy was trained with (CT only), for compensation.
    #[serde(default)]
    pub model: Option<LinearModelMsg>,
}
message!(PolicyMsg, |self| {
    finite("params", &self.params)?;
    finite("exploration_std", &[self.exploration_std])?;
    if let PolicyKind::TimeVaryingLinear { knots, .. } = &self.kind {
        if knots.is_empty() || knots.windows(2).any(|w| !(w[0] < w[1])) {
            return Err(DecodeError::Malformed("knots must be non-empty and increasing".into()));
        }
    }
    if let Some(model) = &self.model {
        let (n, m) = (model.n, model.m);
        if model.wx.len() != n * n || model.wu.len() != n * m || model.bias.len() != n {
            return Err(DecodeError::Malformed("model weights do not fit (n, m)".into()));
        }
        finite("model", &model.wx)?;
        finite("model", &model.wu)?;
        finite("model", &model.bias)?;
    }
    if let PolicyKind::Mlp { horizon: Some(horizon), .. } = self.kind {
        if !(horizon > 0.0 && horizon.is_finite()) {
            return Err(DecodeError::Malformed("mlp horizon must be finite and > 0".into()));
        }
    }
    if self.params.len() != self.kind.n_params() {
        return Err(DecodeError::Malformed(format!(
            "policy has {} parameters, its kind needs {}",
            self.params.len(),
            self.kind.n_params()
        )));
    }
    Ok(())
});

/// What happened to an episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum EpisodeKind {
    /// The learner starts (or retries) an episode: the plant resets, perception draws its schedule.
    Start,
    /// Collection ended: perception delivered every sample (sent by perception).
    End,
    /// The experiment is over; nodes may exit.
    Shutdown,
}

/// `episode`: episode events.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeEvent {
    /// Header.
    pub header: Header,
    /// Episode index.
    pub episode: u64,
    /// The attempt: a new value for each (re)start of an episode; messages of other attempts are stale.
    pub attempt: u64,
    /// The event.
    pub kind: EpisodeKind,
    /// The policy version the episode runs with.
    pub policy_version: u64,
    /// Observations delivered (End only).
    pub samples: u64,
}
message!(EpisodeEvent);

/// `eval`: the true cost of a published policy, computed by the plant (which knows its dynamics).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Eval {
    /// Header.
    pub header: Header,
    /// The episode after which the policy was published.
    pub episode: u64,
    /// The policy evaluated.
    pub policy_version: u64,
    /// Its expected cost, applied continuously and noise-free.
    pub eval_cost: f64,
    /// J* (the optimum over all policies), where a closed form exists.
    pub optimum: Option<f64>,
    /// The best static linear gain's cost, where known.
    pub static_optimum: Option<f64>,
    /// J(u = 0), where known.
    pub zero_cost: Option<f64>,
    /// What eval is compared with: J* for LQR, the LQR gain of the linearisation on a nonlinear plant.
    pub reference_cost: Option<f64>,
    /// max |x_i − x*_i| over the evaluation rollouts, where the plant computed them.
    pub max_deviation: Option<Vec<f64>>,
    /// The cost acting through perception's pipeline (stale states), where the plant can score it.
    #[serde(default)]
    pub eval_latency: Option<f64>,
    /// Its standard error (Monte Carlo over x0 and the latency draws).
    #[serde(default)]
    pub eval_latency_se: Option<f64>,
    /// The same with the controller's model-based compensation (the policy's model).
    #[serde(default)]
    pub eval_latency_compensated: Option<f64>,
    /// The same policy through the same capture schedule with zero latency (paired draws).
    #[serde(default)]
    pub eval_no_latency: Option<f64>,
    /// The learner's method (`ct`, `dt`, `ce`); empty when the plant sends it.
    pub method: String,
}
message!(Eval, |self| {
    let refs = [self.optimum, self.static_optimum, self.zero_cost, self.reference_cost];
    finite("eval references", &refs.into_iter().flatten().collect::<Vec<_>>())?;
    finite("max_deviation", self.max_deviation.as_deref().unwrap_or(&[]))?;
    if self.eval_cost.is_nan() {
        return Err(DecodeError::NonFinite("eval_cost"));
    }
    Ok(())
});

/// Which clock a stack runs on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum ClockMode {
    /// Real time: latency and intervals come from the processes and the transport.
    WallClock,
    /// The plant is the clock and advances in lockstep with commands.
    SimTime,
}

/// The distribution of each episode's initial state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum X0Distribution {
    /// x0 = mean + std ⊙ z, z ~ N(0, I).
    Normal {
        /// Mean (n).
        mean: Vec<f64>,
        /// Per-component standard deviation (n).
        std: Vec<f64>,
    },
    /// x0_i ~ U[low_i, high_i].
    Uniform {
        /// Lower bounds (n).
        low: Vec<f64>,
        /// Upper bounds (n).
        high: Vec<f64>,
    },
}

/// Reply of `plant/spec`: everything an agent may know about the task (not its dynamics).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlantSpec {
    /// Header.
    pub header: Header,
    /// State dimension.
    pub n: usize,
    /// Control dimension.
    pub m: usize,
    /// Episode horizon T (seconds).
    pub horizon: f64,
    /// State cost Q, column-major n×n: g = (x − x*)ᵀQ(x − x*) + (u − u*)ᵀR(u − u*).
    pub q: Vec<f64>,
    /// Control cost R, column-major m×m (positive definite).
    pub r: Vec<f64>,
    /// State set point x* (n).
    pub x_star: Vec<f64>,
    /// Control set point u* (m).
    pub u_star: Vec<f64>,
    /// Where each episode starts.
    pub x0: X0Distribution,
    /// Nominal control interval (seconds).
    pub dt: f64,
    /// Which simulator answers.
    pub simulator: String,
    /// The clock.
    pub mode: ClockMode,
    /// One name per state component (n).
    pub state_names: Vec<String>,
    /// One name per control component (m).
    pub control_names: Vec<String>,
    /// |u_i| ≤ u_max_i, enforced by the plant by clipping; `None`: unbounded.
    pub u_max: Option<Vec<f64>>,
    /// The operating region |x_i − x*_i| ≤ region_i (n) where the task lives; a state outside
    /// it has failed (the pole fell). Learners fit local models inside it. `None`: everywhere.
    pub region: Option<Vec<f64>>,
    /// The robot of a fleet this plant is (its keys live under timeless/<ns>/robot/<i>/);
    /// `None` for a stack's one robot.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robot: Option<u64>,
}
message!(PlantSpec, |self| {
    let (n, m) = (self.n, self.m);
    if n == 0 || m == 0 {
        return Err(DecodeError::Malformed("n and m must be at least 1".into()));
    }
    if self.q.len() != n * n || self.r.len() != m * m {
        return Err(DecodeError::Malformed("q or r has the wrong size".into()));
    }
    if self.x_star.len() != n || self.u_star.len() != m {
        return Err(DecodeError::Malformed("x_star or u_star has the wrong size".into()));
    }
    let (a, b) = match &self.x0 {
        X0Distribution::Normal { mean, std } => (mean, std),
        X0Distribution::Uniform { low, high } => (low, high),
    };
    if a.len() != n || b.len() != n {
        return Err(DecodeError::Malformed("x0 has the wrong size".into()));
    }
    if self.state_names.len() != n || self.control_names.len() != m {
        return Err(DecodeError::Malformed("state_names or control_names has the wrong size".into()));
    }
    if self.u_max.as_ref().is_some_and(|u| u.len() != m || !u.iter().all(|v| *v > 0.0)) {
        return Err(DecodeError::Malformed("u_max must have m entries > 0".into()));
    }
    if !(self.horizon > 0.0 && self.dt > 0.0) {
        return Err(DecodeError::Malformed("horizon and dt must be > 0".into()));
    }
    finite("horizon", &[self.horizon, self.dt])?;
    finite("q", &self.q)?;
    finite("r", &self.r)?;
    finite("x_star", &self.x_star)?;
    finite("u_star", &self.u_star)?;
    finite("x0", a)?;
    finite("x0", b)?;
    if self.region.as_ref().is_some_and(|r| r.len() != n || !r.iter().all(|v| *v > 0.0)) {
        return Err(DecodeError::Malformed("region must have n entries > 0".into()));
    }
    finite("u_max", self.u_max.as_deref().unwrap_or(&[]))?;
    finite("region", self.region.as_deref().unwrap_or(&[]))
});

/// Reply of `perception/spec`: how perception delivers observations (the learner records it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PerceptionSpec {
    /// Header.
    pub header: Header,
    /// Interval family: `uniform`, `exponential` or `normal`.
    pub intervals: String,
    /// Nominal interval dt (from the plant's spec).
    pub dt: f64,
    /// Error rate e of the uniform family U[dt/e, dt·e].
    pub err: f64,
    /// Relative standard deviation of the normal family.
    pub jitter: f64,
    /// Added latency of each delivery (seconds).
    pub latency: f64,
    /// Probability that a sample is dropped.
    pub drop: f64,
    /// The pipeline's processing-time distribution (`lognormal:0.005,0.5` …), if frames are
    /// captured at a fixed rate and processed instead of delivered on the interval schedule.
    #[serde(default)]
    pub latency_dist: Option<String>,
    /// The pipeline's delivery policy: `fifo` or `freshest`.
    #[serde(default)]
    pub delivery: Option<String>,
    /// Standard deviation of the measurement noise on every delivered state, if any.
    #[serde(default)]
    pub obs_noise: Option<f64>,
}
message!(PerceptionSpec, |self| {
    finite("perception spec", &[self.dt, self.err, self.jitter, self.latency, self.drop])
});

/// Reply of `controller/spec`: how the controller acts (the learner records it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ControllerSpec {
    /// Header.
    pub header: Header,
    /// Latency compensation: `none` or `model`.
    pub compensate: String,
    /// The watchdog's timeout (seconds without an observation before the safe command).
    pub watchdog: f64,
}
message!(ControllerSpec, |self| { finite("watchdog", &[self.watchdog]) });

/// Query of `plant/spec` and `plant/reset`: which episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeRequest {
    /// Header.
    pub header: Header,
    /// Episode index.
    pub episode: u64,
}
message!(EpisodeRequest);

/// One due sample of perception's schedule (sim time).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Due {
    /// Observation index within the episode (counts dropped samples too).
    pub index: u64,
    /// When the plant is sampled.
    pub sample_at: f64,
    /// When the observation is delivered (the controller's command holds from then).
    pub deliver_at: f64,
}

/// `perception/schedule` (sim time): every sample perception will deliver this attempt, so the
/// plant can push each due sample instead of being asked for it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Schedule {
    /// Header.
    pub header: Header,
    /// Episode index.
    pub episode: u64,
    /// The episode attempt.
    pub attempt: u64,
    /// The due samples, in time order.
    pub due: Vec<Due>,
}
message!(Schedule, |self| {
    for d in &self.due {
        finite("due", &[d.sample_at, d.deliver_at])?;
        if !(d.sample_at >= 0.0 && d.deliver_at >= d.sample_at) {
            return Err(DecodeError::Malformed("a due sample must have 0 <= sample_at <= deliver_at".into()));
        }
    }
    if self.due.windows(2).any(|w| !(w[0].index < w[1].index && w[0].deliver_at <= w[1].deliver_at)) {
        return Err(DecodeError::Malformed("due samples must be in index and time order".into()));
    }
    Ok(())
});

/// `learner/report`: what the learner saw of an episode, published after training on it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LearnerReport {
    /// Header.
    pub header: Header,
    /// The episode.
    pub episode: u64,
    /// The version of the policy trained on it.
    pub policy_version: u64,
    /// How well the model fitted before this episode predicted its data (relative error).
    pub model_error: Option<f64>,
    /// Seconds of model fitting and policy learning.
    pub train_seconds: f64,
}
message!(LearnerReport, |self| {
    finite("train_seconds", &[self.train_seconds])?;
    finite("model_error", &self.model_error.into_iter().collect::<Vec<_>>())
});

/// Reply of `learner/position`: where the run is (a node that restarts asks it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunPosition {
    /// Header.
    pub header: Header,
    /// The episode running or next.
    pub episode: u64,
    /// Its attempt.
    pub attempt: u64,
    /// The policy version it runs with.
    pub policy_version: u64,
}
message!(RunPosition);

/// `heartbeat/<node>`: a node's progress, ten times a second, from its shell.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Heartbeat {
    /// Header.
    pub header: Header,
    /// The node's name.
    pub node: String,
    /// Its process id (the launcher matches it against the child it started).
    pub pid: u32,
    /// Events handled so far.
    pub handled: u64,
    /// Events waiting in the node's queue.
    pub queued: u64,
    /// Payloads that did not decode.
    pub malformed: u64,
    /// Well-formed messages that did not fit the node's state.
    pub rejected: u64,
    /// Milliseconds the node has spent in the event it is handling (0 when idle).
    pub busy_ms: u64,
    /// Above this, the node counts as stuck (`None`: it may legitimately work for long).
    pub max_busy_ms: Option<u64>,
}
message!(Heartbeat);
