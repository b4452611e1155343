//! The plant's messages: its state, its spec (the task) and the query for it.

use serde::{Deserialize, Serialize};

use super::{finite, Header, Message};
use crate::error::DecodeError;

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
    /// Which state coordinates are angles (n): the cost measures those by their chord,
    /// 2 sin((x_i − x*_i)/2), so it has no 2π jump. Absent: none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub periodic: Option<Vec<bool>>,
}
message!(PlantSpec, |self| {
    let (n, m) = (self.n, self.m);
    if n == 0 || m == 0 {
        return Err(DecodeError::Malformed(format!("n and m must be at least 1 (n = {n}, m = {m})")));
    }
    // Each size error names the field, what it holds and what the declared n and m ask.
    let sized = |field: &str, len: usize, want: usize, of: &str| {
        if len == want {
            Ok(())
        } else {
            Err(DecodeError::Malformed(format!("`{field}` has {len} entries, expected {want} ({of})")))
        }
    };
    sized("q", self.q.len(), n * n, &format!("n×n, n = {n}"))?;
    sized("r", self.r.len(), m * m, &format!("m×m, m = {m}"))?;
    sized("x_star", self.x_star.len(), n, &format!("n = {n}"))?;
    sized("u_star", self.u_star.len(), m, &format!("m = {m}"))?;
    let (a, b, names) = match &self.x0 {
        X0Distribution::Normal { mean, std } => (mean, std, ["x0.Normal.mean", "x0.Normal.std"]),
        X0Distribution::Uniform { low, high } => (low, high, ["x0.Uniform.low", "x0.Uniform.high"]),
    };
    sized(names[0], a.len(), n, &format!("n = {n}"))?;
    sized(names[1], b.len(), n, &format!("n = {n}"))?;
    sized("state_names", self.state_names.len(), n, &format!("n = {n}"))?;
    sized("control_names", self.control_names.len(), m, &format!("m = {m}"))?;
    if let Some(u_max) = &self.u_max {
        sized("u_max", u_max.len(), m, &format!("m = {m}"))?;
        if !u_max.iter().all(|v| *v > 0.0) {
            return Err(DecodeError::Malformed("`u_max` entries must be > 0".into()));
        }
    }
    if !(self.horizon > 0.0) {
        return Err(DecodeError::Malformed(format!("`horizon` must be > 0 (is {})", self.horizon)));
    }
    if !(self.dt > 0.0) {
        return Err(DecodeError::Malformed(format!("`dt` must be > 0 (is {})", self.dt)));
    }
    finite("horizon", &[self.horizon])?;
    finite("dt", &[self.dt])?;
    finite("q", &self.q)?;
    finite("r", &self.r)?;
    finite("x_star", &self.x_star)?;
    finite("u_star", &self.u_star)?;
    finite("x0", a)?;
    finite("x0", b)?;
    if let Some(region) = &self.region {
        sized("region", region.len(), n, &format!("n = {n}"))?;
        if !region.iter().all(|v| *v > 0.0) {
            return Err(DecodeError::Malformed("`region` entries must be > 0".into()));
        }
    }
    if let Some(periodic) = &self.periodic {
        sized("periodic", periodic.len(), n, &format!("n = {n}"))?;
    }
    finite("u_max", self.u_max.as_deref().unwrap_or(&[]))?;
    finite("region", self.region.as_deref().unwrap_or(&[]))
});

/// Query of `plant/spec` and `plant/reset`: which episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeRequest {
    /// Header.
    pub header: Header,
    /// Episode index.
    pub episode: u64,
}
message!(EpisodeRequest);
