//! The expected cost of a closed loop that acts on stale observations: each command answers a
//! state captured earlier, and holds from its delivery until the next one. With model-based
//! compensation the controller first predicts the state at delivery by integrating a model over
//! the commands it has applied since the capture.

use nalgebra::{DMatrix, DVector};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::error::{CoreError, Result};
use crate::eval::expected::Estimate;
use crate::eval::LatencyScore;
use crate::lqr::LqrTask;
use crate::model::AffineModel;
use crate::ode::{integrate, NoObserver, OdeSystem, SolveOptions, Tolerances};
use crate::policy::ControlLaw;
use crate::sim::latency::{draw_captures, LatencyDistribution, Pipeline};
use crate::sim::task::TaskSpec;

/// ẋ = Ax + Bu with u held, plus the running cost xᵀQx + uᵀRu (or only the state, for a model).
pub struct Held<'a> {
    a: &'a DMatrix<f64>,
    b: &'a DMatrix<f64>,
    bias: Option<&'a DVector<f64>>,
    cost: Option<(&'a DMatrix<f64>, &'a DMatrix<f64>)>,
    u: DVector<f64>,
    /// Scratch for ẋ, Qx and Ru: the right-hand side allocates nothing.
    scratch: (DVector<f64>, DVector<f64>, DVector<f64>),
}

impl<'a> Held<'a> {
    fn new(
        a: &'a DMatrix<f64>,
        b: &'a DMatrix<f64>,
        bias: Option<&'a DVector<f64>>,
        cost: Option<(&'a DMatrix<f64>, &'a DMatrix<f64>)>,
    ) -> Self {
        let (n, m) = (a.nrows(), b.ncols());
        let scratch = (DVector::zeros(n), DVector::zeros(n), DVector::zeros(m));
        Self { a, b, bias, cost, u: DVector::zeros(m), scratch }
    }
}

impl<'a> Held<'a> {
    /// The closed loop of an LQR task, with its running cost.
    pub fn lqr(task: &'a LqrTask) -> Self {
        Self::new(&task.a, &task.b, None, Some((&task.q, &task.r)))
    }
}

impl OdeSystem for Held<'_> {
    fn dim(&self) -> usize {
        self.a.nrows() + usize::from(self.cost.is_some())
    }
    fn rhs(&mut self, _t: f64, y: &[f64], dydt: &mut [f64]) {
        let n = self.a.nrows();
        let x = nalgebra::DVectorView::from_slice(&y[..n], n);
        let (xdot, qx, ru) = &mut self.scratch;
        xdot.gemv(1.0, self.a, &x, 0.0);
        xdot.gemv(1.0, self.b, &self.u, 1.0);
        if let Some(c) = self.bias {
            *xdot += c;
        }
        dydt[..n].copy_from_slice(xdot.as_slice());
        if let Some((q, r)) = self.cost {
            qx.gemv(1.0, q, &x, 0.0);
            ru.gemv(1.0, r, &self.u, 0.0);
            dydt[n] = x.dot(qx) + self.u.dot(ru);
        }
    }
}

fn advance<S: OdeSystem + ?Sized>(sys: &mut S, y: &mut [f64], from: f64, to: f64) -> Result<()> {
    if to > from {
        integrate(sys, &SolveOptions::dopri5_at(Tolerances::SIMULATION), from, to, y, &mut NoObserver)?;
    }
    Ok(())
}

/// x̂(to) from x(from) by the model, over the commands `history` (time from which each holds,
/// in order): what a controller that compensates latency acts on.
pub fn predict(
    model: &AffineModel,
    x: &[f64],
    from: f64,
    to: f64,
    history: &[(f64, DVector<f64>)],
) -> Result<Vec<f64>> {
    let mut sys = Held::new(model.wx(), model.wu(), Some(model.bias()), None);
    let in_effect = |s: f64| history.iter().rev().find(|(start, _)| *start <= s).map(|(_, u)| u);
    let mut cuts: Vec<f64> = history.iter().map(|(s, _)| *s).filter(|s| *s > from && *s < to).collect();
    cuts.push(to);
    let (mut y, mut t) = (x.to_vec(), from);
    for cut in cuts {
        match in_effect(t) {
            Some(u) => sys.u.copy_from(u),
            None => sys.u.fill(0.0),
        }
        advance(&mut sys, &mut y, t, cut)?;
        t = cut;
    }
    Ok(y)
}

/// A closed loop integrated between deliveries with its control held; the ODE's state is
/// (x, running cost), the cost last.
pub trait HeldLoop: OdeSystem {
    /// Holds `u` from now on (a plant with bounds clips it).
    fn hold(&mut self, u: &[f64]);
}

impl HeldLoop for Held<'_> {
    fn hold(&mut self, u: &[f64]) {
        self.u.copy_from_slice(u);
    }
}

/// How to score a law under latency: the pipeline, the model a compensating controller
/// predicts with, and the Monte Carlo size and seed.
#[derive(Debug, Clone, Copy)]
pub struct LatencyScoring<'a> {
    /// The perception pipeline the law acts through.
    pub pipeline: &'a Pipeline,
    /// With a model, each command acts on its prediction of the state at delivery.
    pub compensate: Option<&'a AffineModel>,
    /// Rollouts (≥ 2).
    pub rollouts: usize,
    /// Seed of the x0 and latency draws.
    pub seed: u64,
}

impl LatencyScoring<'_> {
    /// E[J] of `law` on the closed loop `sys` of the task `spec`, by seeded rollouts (x0 and the
    /// pipeline's draws from one stream per rollout, so two scorings with the same seed see the
    /// same x0 and latencies: their difference is paired).
    pub fn estimate<S: HeldLoop>(&self, sys: &mut S, spec: &TaskSpec, law: &ControlLaw) -> Result<Estimate> {
        if self.rollouts < 2 {
            return Err(CoreError::InvalidDimension { field: "rollouts", reason: "need at least 2".into() });
        }
        let (n, m, horizon, pipeline) = (spec.n(), spec.m(), spec.horizon, self.pipeline);
        let mut costs = Vec::with_capacity(self.rollouts);
        let mut scratch = Vec::new();
        for r in 0..self.rollouts {
            let mut rng = ChaCha8Rng::seed_from_u64(self.seed ^ (r as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15));
            let x0 = spec.x0.sample(&mut rng);
            let due = draw_captures(&pipeline.capture, &pipeline.latency, pipeline.delivery, horizon, &mut rng).due;
            // Events in time order: captures record the true state, deliveries set the command.
            let mut events: Vec<(f64, bool, usize)> = Vec::with_capacity(2 * due.len());
            for (k, d) in due.iter().enumerate() {
                events.push((d.sample_at, false, k));
                events.push((d.deliver_at, true, k));
            }
            events.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            let mut y = x0;
            y.push(0.0);
            let mut u = vec![0.0; m];
            sys.hold(&u);
            let (mut t, mut captured) = (0.0, vec![Vec::new(); due.len()]);
            let mut history: Vec<(f64, DVector<f64>)> = Vec::new();
            for (at, delivery, k) in events {
                advance(sys, &mut y, t, at)?;
                t = t.max(at);
                if !delivery {
                    captured[k] = y[..n].to_vec();
                    continue;
                }
                let x = match self.compensate {
                    Some(model) => predict(model, &captured[k], due[k].sample_at, at, &history)?,
                    None => captured[k].clone(),
                };
                law.control_into(at, &x, &mut u, &mut scratch);
                sys.hold(&u);
                // What the controller knows: the commands it sent.
                history.push((at, DVector::from_column_slice(&u)));
            }
            advance(sys, &mut y, t, horizon)?;
            costs.push(if y[n].is_finite() { y[n] } else { f64::INFINITY });
        }
        let mean = costs.iter().sum::<f64>() / self.rollouts as f64;
        let var = costs.iter().map(|c| (c - mean).powi(2)).sum::<f64>() / (self.rollouts - 1) as f64;
        Ok(Estimate { mean, std_error: (var / self.rollouts as f64).sqrt() })
    }
}

/// Rollouts of a plant's score under latency (each Monte Carlo estimate).
pub const SCORE_ROLLOUTS: usize = 64;
/// Seed of the x0 and latency draws of a plant's score under latency.
pub const SCORE_SEED: u64 = 0xe3;

/// A plant's score of `law` through `pipeline` (what it publishes with each evaluation): the
/// cost acting on stale states, with `model`'s compensation, and through the same capture with
/// zero latency, all on the same x0 and draws ([`SCORE_ROLLOUTS`] from [`SCORE_SEED`]).
pub fn score_under_latency<S: HeldLoop>(
    sys: &mut S,
    spec: &TaskSpec,
    law: &ControlLaw,
    pipeline: &Pipeline,
    model: Option<&AffineModel>,
) -> Result<LatencyScore> {
    let scoring =
        |pipeline, compensate| LatencyScoring { pipeline, compensate, rollouts: SCORE_ROLLOUTS, seed: SCORE_SEED };
    let fresh = Pipeline { latency: LatencyDistribution::Const(0.0), ..pipeline.clone() };
    let stale = scoring(pipeline, None).estimate(sys, spec, law)?;
    let compensated = match model {
        Some(m) => Some(scoring(pipeline, Some(m)).estimate(sys, spec, law)?.mean),
        None => None,
    };
    let no_latency = scoring(&fresh, None).estimate(sys, spec, law)?.mean;
    Ok(LatencyScore { cost: stale.mean, std_error: stale.std_error, compensated, no_latency: Some(no_latency) })
}

/// E[J] of `law` on `task` when it acts through `pipeline`, by `rollouts` seeded rollouts (see
/// [`LatencyScoring::estimate`]). With `compensate`, each command acts on the model's
/// prediction of the state at delivery.
pub fn cost_under_latency(
    task: &LqrTask,
    law: &ControlLaw,
    pipeline: &Pipeline,
    compensate: Option<&AffineModel>,
    rollouts: usize,
    seed: u64,
) -> Result<Estimate> {
    // x0 ~ N(0, I), the LQR task's distribution; dt is only declared.
    let spec = task.task_spec(0.01)?;
    let mut sys = Held::lqr(task);
    LatencyScoring { pipeline, compensate, rollouts, seed }.estimate(&mut sys, &spec, law)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lqr::{RiccatiOptimum, StaticOptimum};
    use crate::policy::{LinearPolicy, Policy};
    use crate::sim::intervals::IntervalDistribution;
    use crate::sim::latency::DeliveryPolicy;

    fn setting(latency: LatencyDistribution) -> Pipeline {
        Pipeline { capture: IntervalDistribution::consistent(0.01).unwrap(), latency, delivery: DeliveryPolicy::Fifo }
    }

    /// The (4, 2) task and its best static gain.
    fn task_and_gain() -> (LqrTask, ControlLaw) {
        let task = LqrTask::random(4, 2, 3).unwrap();
        let k = StaticOptimum::solve(&task, &RiccatiOptimum::solve(&task).unwrap()).unwrap().gain;
        let mut p = LinearPolicy::zeros(4, 2, false).unwrap();
        p.params_mut().copy_from_slice(k.as_slice());
        (task, ControlLaw::Feedback(Box::new(p)))
    }

    #[test]
    fn with_the_true_model_compensation_recovers_the_no_latency_cost() {
        let (task, law) = task_and_gain();
        let exact = AffineModel::new(task.a.clone(), task.b.clone());
        let none = cost_under_latency(&task, &law, &setting(LatencyDistribution::Const(0.0)), None, 64, 1).unwrap();
        let stale = setting(LatencyDistribution::Const(0.005));
        let late = cost_under_latency(&task, &law, &stale, None, 64, 1).unwrap();
        let fixed = cost_under_latency(&task, &law, &stale, Some(&exact), 64, 1).unwrap();
        // The same x0 in each: the compensated loop differs only by u = 0 in the first 5 ms.
        assert!((fixed.mean / none.mean - 1.0).abs() < 0.01, "{} vs {}", fixed.mean, none.mean);
        assert!(late.mean > fixed.mean, "latency without compensation costs more: {} vs {}", late.mean, fixed.mean);
    }

    #[test]
    fn zero_latency_at_a_fine_rate_approaches_the_continuous_cost() {
        let (task, law) = task_and_gain();
        let fine = Pipeline {
            capture: IntervalDistribution::consistent(0.001).unwrap(),
            ..setting(LatencyDistribution::Const(0.0))
        };
        let est = cost_under_latency(&task, &law, &fine, None, 400, 5).unwrap();
        let continuous = crate::eval::expected::evaluate_law(&task, &law);
        // Monte Carlo over x0 ~ N(0, I): within 4 standard errors (plus the 1 ms hold's bias).
        assert!((est.mean - continuous).abs() < 4.0 * est.std_error + 0.01 * continuous, "{est:?} vs {continuous}");
    }
}
