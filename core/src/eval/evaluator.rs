//! What judges a policy on the true plant: the [`Evaluate`] trait, its answer, and the LQR
//! task's exact evaluator.

use crate::error::Result;
use crate::eval::expected::evaluate_law;
use crate::eval::{LatencyScore, References};
use crate::lqr::{LqrTask, RiccatiOptimum, StaticOptimum};
use crate::policy::ControlLaw;
use crate::sim::latency::Pipeline;

/// The true cost of a control law, and how far the state strayed from the set point.
#[derive(Debug, Clone, PartialEq)]
pub struct Evaluation {
    /// Expected cost (+∞ if the closed loop diverges).
    pub cost: f64,
    /// max |x_i − x*_i| over the evaluation set and the horizon, where rollouts computed it.
    pub max_deviation: Option<Vec<f64>>,
    /// The fraction of evaluation rollouts that met the task's success criterion, where it has one.
    pub success_rate: Option<f64>,
}

/// What knows the true cost of a control law on a simulator's task (run off the simulation).
pub trait Evaluate: Send + Sync {
    /// The true expected cost of `law` applied continuously.
    fn evaluate(&self, law: &ControlLaw) -> Evaluation;
    /// The references (may take seconds: J* and the best static gain of (64, 8) take ≈ 20 s).
    fn references(&self) -> Result<References>;
    /// Whether [`Evaluate::quick_references`] is a cheaper subset worth computing first.
    fn has_quick_references(&self) -> bool {
        false
    }
    /// The references cheap enough for a run's first evaluation (LQR: J* and J(0), not the
    /// best static gain's search); [`Evaluate::references`] completes them.
    fn quick_references(&self) -> Result<References> {
        self.references()
    }
    /// The bytes that determine `references()`, for a cache keyed by content; None where they
    /// are not worth caching.
    fn reference_key(&self) -> Option<Vec<u8>> {
        None
    }
    /// The cost of `law` acting through a perception pipeline (mean, standard error), and with
    /// compensation by `model`, where this evaluator can score it.
    fn under_latency(
        &self,
        _law: &ControlLaw,
        _pipeline: &Pipeline,
        _model: Option<&crate::model::AffineModel>,
    ) -> Option<LatencyScore> {
        None
    }
}

impl Evaluate for LqrTask {
    fn evaluate(&self, law: &ControlLaw) -> Evaluation {
        Evaluation { cost: evaluate_law(self, law), max_deviation: None, success_rate: None }
    }
    fn references(&self) -> Result<References> {
        let ric = RiccatiOptimum::solve(self)?;
        let st = StaticOptimum::solve(self, &ric)?;
        Ok(References {
            optimum: Some(ric.cost),
            static_optimum: Some(st.cost),
            zero_cost: Some(self.zero_cost()),
            reference_cost: Some(ric.cost),
        })
    }
    fn has_quick_references(&self) -> bool {
        true
    }
    fn quick_references(&self) -> Result<References> {
        let ric = RiccatiOptimum::solve(self)?;
        Ok(References {
            optimum: Some(ric.cost),
            static_optimum: None,
            zero_cost: Some(self.zero_cost()),
            reference_cost: Some(ric.cost),
        })
    }
    fn reference_key(&self) -> Option<Vec<u8>> {
        // Bump the revision when the Riccati or static-gain solvers change their results.
        const REVISION: u32 = 1;
        let mut key = format!("lqr-references r{REVISION} n{} m{}", self.a.nrows(), self.b.ncols()).into_bytes();
        for v in self.a.iter().chain(self.b.iter()).chain(self.q.iter()).chain(self.r.iter()).chain([&self.horizon]) {
            key.extend(v.to_bits().to_le_bytes());
        }
        Some(key)
    }
    fn under_latency(
        &self,
        law: &ControlLaw,
        pipeline: &Pipeline,
        model: Option<&crate::model::AffineModel>,
    ) -> Option<LatencyScore> {
        let spec = self.task_spec(0.01).ok()?;
        let mut sys = crate::eval::latency_cost::Held::lqr(self);
        crate::eval::latency_cost::score_under_latency(&mut sys, &spec, law, pipeline, model).ok()
    }
}
