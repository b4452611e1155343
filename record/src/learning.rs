//! What one episode's learning did, recorded so a learner that stopped improving is visible.

use serde::{Deserialize, Serialize};

/// What one episode's policy learning did (CT and DT): results.json records it per episode, so
/// a method that stopped updating is visible instead of frozen silently.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct StepTally {
    /// Gradient steps attempted.
    pub steps: usize,
    /// Steps whose model rollout diverged or whose cost or gradient was not finite: the policy
    /// was moved back towards the last parameters that gave a finite cost (backtracking).
    pub skipped: usize,
    /// Steps whose cost rose above the rise factor times the accepted steps' running mean:
    /// backtracked like a divergence.
    pub rises: usize,
    /// Gradients whose norm was clipped.
    pub clipped: usize,
    /// Steps taken with the model damped (its rollout grew more than tenfold, or diverged).
    pub damped: usize,
    /// Solver steps accepted (forward and backward; DT counts its H steps).
    pub solver_accepted: usize,
    /// Solver steps rejected.
    pub solver_rejected: usize,
    /// Episodes whose new policy the model predicted worse than the one it replaced, which was
    /// kept (model-based policy selection, a swing-up default).
    #[serde(default)]
    pub kept_previous: usize,
}

impl StepTally {
    /// Adds `other` into `self`.
    pub fn add(&mut self, other: &StepTally) {
        self.steps += other.steps;
        self.skipped += other.skipped;
        self.rises += other.rises;
        self.clipped += other.clipped;
        self.damped += other.damped;
        self.solver_accepted += other.solver_accepted;
        self.solver_rejected += other.solver_rejected;
        self.kept_previous += other.kept_previous;
    }
}

/// What one trajectory-matching model fit did (`--derivatives none`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FlowFitReport {
    /// Trial steps taken.
    pub iterations: usize,
    /// Trial steps rejected (the objective rose; the damping was raised).
    pub rejected: usize,
    /// Σ‖r‖² at the start.
    pub initial_rss: f64,
    /// Σ‖r‖² at the end.
    pub final_rss: f64,
    /// Whether the relative decrease fell below the tolerance.
    pub converged: bool,
}

/// Where one update's seconds went: `train_seconds` is fit + policy + selection.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct TrainPhases {
    /// Turning the episode into transitions, scoring the old model on them, buffering them.
    pub prepare: f64,
    /// Fitting the model (ridge and its GCV, an ensemble's members, a residual network).
    pub fit: f64,
    /// The policy's gradient steps.
    pub policy: f64,
    /// The model's predictions that choose between the new policy and the old one.
    pub selection: f64,
    /// Gradient steps the policy phase took (its rate: `policy_steps / policy`).
    pub policy_steps: u64,
}
