//! What a learner saves and resumes from: its counters, parameters, optimiser moments, the
//! model fit's state and the exact position of its random stream.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::model::{MlpResidualState, RegressionState};
use crate::optim::Adam;

/// A ChaCha8 stream's exact position.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RngState {
    /// The 32-byte seed.
    pub seed: [u8; 32],
    /// The stream number.
    pub stream: u64,
    /// The word position (u128, split for JSON).
    pub word_pos: (u64, u64),
}

impl RngState {
    /// The position of `rng`.
    pub fn of(rng: &ChaCha8Rng) -> Self {
        let pos = rng.get_word_pos();
        Self { seed: rng.get_seed(), stream: rng.get_stream(), word_pos: ((pos >> 64) as u64, pos as u64) }
    }

    /// An RNG at this position.
    pub fn rng(&self) -> ChaCha8Rng {
        let mut rng = ChaCha8Rng::from_seed(self.seed);
        rng.set_stream(self.stream);
        rng.set_word_pos(((self.word_pos.0 as u128) << 64) | self.word_pos.1 as u128);
        rng
    }
}

/// Everything a learner needs to continue exactly where it stopped, except its buffer (which a
/// checkpoint appends to instead of rewriting).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LearnerSnapshot {
    /// Episodes completed.
    pub episodes: usize,
    /// Policy parameters.
    pub params: Vec<f64>,
    /// The parameters the policy steps go on training when the selection kept the deployed
    /// policy (same shape as `params`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub candidate: Option<Vec<f64>>,
    /// The policy optimiser's moments (CT and DT).
    pub optimizer: Option<Adam>,
    /// Policy steps skipped so far.
    pub skipped: usize,
    /// The policy step's running gradient norm, which its clip is relative to.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub grad_scale: Option<f64>,
    /// The model regression.
    pub regression: RegressionState,
    /// The mlp model's residual network.
    #[serde(default)]
    pub residual: Option<MlpResidualState>,
    /// The residual networks of an ensemble's members (or of an mlp model on angles).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub ensemble: Vec<MlpResidualState>,
    /// The learner's own random stream.
    pub rng: RngState,
    /// CE's neural model linearised at the goal (A, then B, column-major), from which its gain
    /// is recomputed on resume (from the affine model otherwise).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ce_linearisation: Option<(Vec<f64>, Vec<f64>)>,
}
