//! Flags of the learner node.

use std::path::PathBuf;

use clap::Args;
use timeless_core::learner::Method;
use timeless_node::{CommonArgs, LearnerArgs, UsageError};

/// Flags of the learner node.
#[derive(Debug, Clone, Args)]
pub struct LearnerNodeConfig {
    /// Connection, namespace and clock.
    #[command(flatten)]
    pub common: CommonArgs,
    /// The agent: ct (continuous time), dt (discrete-time baseline), ce (certainty equivalence).
    #[arg(long, default_value = "ct", value_parser = timeless_node::named::<Method>())]
    pub method: Method,
    /// Episodes to run.
    #[arg(long, default_value_t = 30)]
    pub episodes: u64,
    /// Seed of the learner's randomness (also recorded as the run's seed).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output folder: eval.csv, results.json, the checkpoint (state.json, buffer.cbor).
    #[arg(long, default_value = "runs/learner")]
    pub out: PathBuf,
    /// Resume from the checkpoint in --out (the launcher passes it when it restarts the learner).
    #[arg(long)]
    pub resume: bool,
    /// Nodes to wait for before the first episode (the control path is always waited for).
    #[arg(long, value_delimiter = ',', default_value = "plant,perception,controller")]
    pub wait_for: Vec<String>,
    /// Learn from a fleet of this many robots (their nodes under timeless/<ns>/robot/<i>/, started
    /// with --robot i): every episode runs on all of them, one update learns from all their
    /// samples, with the policy-learning work of that many single-robot episodes (core's
    /// `LearnerConfig::for_fleet`). Unset: the stack's one robot.
    #[arg(long)]
    pub robots: Option<u64>,
    /// Retry the episode in flight after this many seconds without progress.
    #[arg(long, default_value_t = 3.0)]
    pub retry_after: f64,
    /// The learner's settings.
    #[command(flatten)]
    pub learner: LearnerArgs,
}

impl LearnerNodeConfig {
    /// Checks the node's own values (the learner settings are checked by core).
    pub fn validate(&self) -> Result<(), UsageError> {
        if self.episodes == 0 {
            return Err(UsageError::new("episodes", "must be at least 1"));
        }
        if let Some(robots) = self.robots.filter(|r| !(1..=timeless_msgs::MAX_ROBOTS).contains(r)) {
            let why = format!("{robots} (a fleet has 1 to {} robots)", timeless_msgs::MAX_ROBOTS);
            return Err(UsageError::new("robots", why));
        }
        if !(self.retry_after.is_finite() && self.retry_after > 0.0) {
            return Err(UsageError::new("retry-after", format!("{} (must be > 0)", self.retry_after)));
        }
        Ok(())
    }
}
