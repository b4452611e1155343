//! The true expected cost of a learned policy on the real task.

use nalgebra::DMatrix;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::error::{CoreError, Result};
use crate::gradient::ClosedLoopCost;
use crate::lqr::{affine_policy_cost, time_varying_gain_cost, LqrTask};
use crate::model::AffineModel;
use crate::ode::{integrate, NoObserver, OdeSystem, SolveOptions, Tolerances};
use crate::policy::{ControlLaw, Policy};

/// A Monte-Carlo estimate: mean and its standard error.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// Sample mean.
    pub mean: f64,
    /// Standard error of the mean.
    pub std_error: f64,
}

/// E[J(π)] with π applied continuously on [0, T]: closed form for affine policies, else
/// Monte Carlo with 512 seeded rollouts. Returns +∞ if the closed loop diverges.
pub fn evaluate_policy(task: &LqrTask, policy: &dyn Policy) -> f64 {
    match policy.as_affine() {
        Some((k, k0)) => affine_policy_cost(task, &k, &k0),
        None => monte_carlo_cost(task, policy, 512, 0).map(|e| e.mean).unwrap_or(f64::INFINITY),
    }
}

/// E[J] of any control law applied continuously on the true task (+∞ if it diverges).
pub fn evaluate_law(task: &LqrTask, law: &ControlLaw) -> f64 {
    match law {
        ControlLaw::Feedback(p) => evaluate_policy(task, &**p),
        ControlLaw::TimeVarying { .. } => time_varying_gain_cost(task, &mut |t, k| {
            law.gain_at(t, k);
        })
        .unwrap_or(f64::INFINITY),
    }
}

/// E[J(π)] by `samples` rollouts from x0 ~ N(0, I) (seeded), solved by Dopri5 at rtol 1e-8.
pub fn monte_carlo_cost(task: &LqrTask, policy: &dyn Policy, samples: usize, seed: u64) -> Result<Estimate> {
    if samples < 2 {
        return Err(CoreError::InvalidDimension { field: "samples", reason: "need at least 2".into() });
    }
    let n = task.n();
    let model = AffineModel::new(task.a.clone(), task.b.clone());
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let x0 = DMatrix::from_fn(n, samples, |_, _| StandardNormal.sample(&mut rng));
    let mut closed = ClosedLoopCost::new(&model, policy, &task.q, &task.r, samples, 1.0);
    let mut y = closed.initial_state(&x0);
    let opts = SolveOptions::dopri5_at(Tolerances::EVALUATION);
    integrate(&mut closed, &opts, 0.0, task.horizon, &mut y, &mut NoObserver)?;
    debug_assert_eq!(y.len(), closed.dim());
    let costs = closed.column_costs(&y);
    let mean = costs.iter().sum::<f64>() / samples as f64;
    let var = costs.iter().map(|c| (c - mean).powi(2)).sum::<f64>() / (samples - 1) as f64;
    Ok(Estimate { mean, std_error: (var / samples as f64).sqrt() })
}
