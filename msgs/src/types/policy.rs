//! The learner's policy on the wire: its family, parameters and model.

use serde::{Deserialize, Serialize};

use super::{finite, Header, Message};
use crate::error::DecodeError;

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
    /// u = W2 tanh(W1 φ(x) + b1) + b2: params W1, b1, W2, b2, each column-major; with a
    /// `horizon` T, time is an input, u = W2 tanh(W1 φ(x) + w_t·t/T + b1) + b2, and w_t follows
    /// b2. φ(x) = x, or with `periodic`, each angle θ replaced by (sin θ, cos θ) in place.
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
        /// The bound of a squashed output, u = u_max ⊙ tanh(W2 tanh(…) + b2) (absent: none).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        u_max: Option<Vec<f64>>,
        /// Which of the n inputs are angles, read as (sin θ, cos θ): W1 then has n + (their
        /// count) columns (absent: none).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        periodic: Option<Vec<bool>>,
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
            Self::Mlp { n, m, hidden, horizon, periodic, .. } => {
                let angles = periodic.as_ref().map_or(0, |p| p.iter().filter(|a| **a).count());
                hidden * (n + angles) + hidden + m * hidden + m + if horizon.is_some() { *hidden } else { 0 }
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
    if let PolicyKind::Mlp { m, u_max: Some(u_max), .. } = &self.kind {
        if u_max.len() != *m || !u_max.iter().all(|u| *u > 0.0 && u.is_finite()) {
            return Err(DecodeError::Malformed(format!("mlp `u_max` must have m = {m} finite entries > 0")));
        }
    }
    if let PolicyKind::Mlp { n, periodic: Some(periodic), .. } = &self.kind {
        if periodic.len() != *n {
            return Err(DecodeError::Malformed(format!("mlp `periodic` must have n = {n} entries")));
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
