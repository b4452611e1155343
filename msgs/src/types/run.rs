//! The run: episode events, evaluations, the learner's reports and position, heartbeats.

use serde::{Deserialize, Serialize};

use super::{finite, Header, Message};
use crate::error::DecodeError;
/// Where an update's seconds went: the record's type, sent as is.
pub use timeless_record::TrainPhases;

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
    /// The fraction of evaluation starts whose rollout met the plant's success criterion (the
    /// pendulum swing-up: within 0.2 rad of upright over the last 20 % of T); absent: none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub success_rate: Option<f64>,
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
    /// Wall seconds the plant took to compute the references in this message (its quick ones
    /// first, then the complete ones: `static_optimum` absent until those are known).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub references_seconds: Option<f64>,
}
message!(Eval, |self| {
    let refs = [self.optimum, self.static_optimum, self.zero_cost, self.reference_cost, self.references_seconds];
    finite("eval references", &refs.into_iter().flatten().collect::<Vec<_>>())?;
    finite("max_deviation", self.max_deviation.as_deref().unwrap_or(&[]))?;
    if self.eval_cost.is_nan() {
        return Err(DecodeError::NonFinite("eval_cost"));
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
    /// How much an ensemble's members disagreed on this episode's data before fitting on it
    /// (relative to how much ẋ varies there); absent without an ensemble.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model_spread: Option<f64>,
    /// Where the update's time went (absent from learners that do not time it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub phases: Option<TrainPhases>,
}
message!(LearnerReport, |self| {
    finite("train_seconds", &[self.train_seconds])?;
    if let Some(p) = self.phases {
        finite("phases", &[p.prepare, p.fit, p.policy, p.selection])?;
    }
    finite("model_error", &self.model_error.into_iter().collect::<Vec<_>>())?;
    finite("model_spread", &self.model_spread.into_iter().collect::<Vec<_>>())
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
    /// Microseconds the node has spent handling events and publishing their outputs since it
    /// started: its own time per message is the difference over `handled`'s.
    #[serde(default)]
    pub work_us: u64,
}
message!(Heartbeat);
