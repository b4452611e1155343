//! The solver's error tolerances, and every pair the crate solves at, named once here.

/// Relative and absolute error tolerances.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Tolerances {
    /// Relative tolerance.
    pub rtol: f64,
    /// Absolute tolerance.
    pub atol: f64,
}

impl Tolerances {
    /// Learning: the policy step's rollouts and adjoints, model solves (the learner's default;
    /// its swing-up defaults loosen rtol).
    pub const LEARNING: Self = Self { rtol: 1e-6, atol: 1e-8 };
    /// Scoring a policy: expected costs, rollouts of the evaluator, the Riccati solve of a model.
    pub const EVALUATION: Self = Self { rtol: 1e-8, atol: 1e-10 };
    /// A plant's own motion: the simulated plant between commands, latency predictions on the
    /// true dynamics.
    pub const SIMULATION: Self = Self { rtol: 1e-9, atol: 1e-11 };
    /// The reference J*: the finite-horizon Riccati optimum of the true task.
    pub const OPTIMUM: Self = Self { rtol: 1e-10, atol: 1e-12 };
}

impl Default for Tolerances {
    fn default() -> Self {
        Self::LEARNING
    }
}
