//! The replay buffer of observed transitions.

use crate::error::{all_finite, CoreError, Result};

/// One observation: the state and held control at time t, the true derivative there, and the
/// state one control interval h later.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Transition {
    /// Sample time within the episode.
    pub t: f64,
    /// The control interval that followed.
    pub h: f64,
    /// State x(t).
    pub x: Vec<f64>,
    /// Applied control u(t) (policy plus exploration noise).
    pub u: Vec<f64>,
    /// Derivative ẋ(t) = f(x, u): what the continuous-time learner fits.
    pub xdot: Vec<f64>,
    /// State x(t + h): what the discrete-time learner fits.
    pub x_next: Vec<f64>,
}

/// All transitions seen so far (Algorithm 1's buffer), validated on entry.
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub struct ReplayBuffer {
    n: usize,
    m: usize,
    items: Vec<Transition>,
}

impl ReplayBuffer {
    /// An empty buffer for states of dimension `n` and controls of dimension `m`.
    pub fn new(n: usize, m: usize) -> Self {
        Self { n, m, items: Vec::new() }
    }

    /// Appends a transition after checking its shape and that it is finite.
    pub fn push(&mut self, tr: Transition) -> Result<()> {
        let shape_ok =
            tr.x.len() == self.n && tr.xdot.len() == self.n && tr.x_next.len() == self.n && tr.u.len() == self.m;
        if !shape_ok {
            return Err(CoreError::InvalidDimension {
                field: "transition",
                reason: format!("expected x, xdot, x_next of length {} and u of length {}", self.n, self.m),
            });
        }
        all_finite("transition.x", &tr.x)?;
        all_finite("transition.u", &tr.u)?;
        all_finite("transition.xdot", &tr.xdot)?;
        all_finite("transition.x_next", &tr.x_next)?;
        all_finite("transition.t", &[tr.t, tr.h])?;
        self.items.push(tr);
        Ok(())
    }

    /// Number of transitions.
    pub fn len(&self) -> usize {
        self.items.len()
    }

    /// Whether the buffer is empty.
    pub fn is_empty(&self) -> bool {
        self.items.is_empty()
    }

    /// All transitions, oldest first.
    pub fn items(&self) -> &[Transition] {
        &self.items
    }

    /// State dimension.
    pub fn n(&self) -> usize {
        self.n
    }

    /// Control dimension.
    pub fn m(&self) -> usize {
        self.m
    }
}
