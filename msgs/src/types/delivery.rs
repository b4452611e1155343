//! Perception and the controller: observations, commands, the schedule, their specs.

use serde::{Deserialize, Serialize};

use super::{finite, Header, Message};
use crate::error::DecodeError;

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
