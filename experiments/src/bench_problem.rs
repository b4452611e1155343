//! The benchmark problem shared by `bench` and `bench --peer`: a (n, m) task, the true model, a
//! trained-like gain and a batch of 8 initial states, and the timing of one gradient on it.

use std::time::Instant;

use anyhow::Result;
use nalgebra::DMatrix;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use timeless_core::gradient::{ClosedLoopCost, CostGradient, GradientReport};
use timeless_core::lqr::{LqrTask, RiccatiOptimum};
use timeless_core::model::AffineModel;
use timeless_core::policy::{LinearPolicy, Policy};

use crate::results::median;

/// One benchmark problem.
pub(crate) struct Setup {
    pub(crate) task: LqrTask,
    pub(crate) model: AffineModel,
    pub(crate) policy: LinearPolicy,
    pub(crate) x0: DMatrix<f64>,
}

/// The benchmark problem: the true model, a trained-like gain (Riccati K(T/2)), batch 8.
pub(crate) fn setup(n: usize, m: usize) -> Result<Setup> {
    let task = LqrTask::random(n, m, 0)?;
    let riccati = RiccatiOptimum::solve(&task)?;
    let policy = LinearPolicy::from_gain(&riccati.gain(0.5 * task.horizon))?;
    let model = AffineModel::new(task.a.clone(), task.b.clone());
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let x0 = DMatrix::from_fn(n, 8, |_, _| StandardNormal.sample(&mut rng));
    Ok(Setup { task, model, policy, x0 })
}

/// One gradient timed: the median over the repetitions, the last run's report and gradient.
pub(crate) struct GradientTiming {
    /// Median seconds of one gradient.
    pub(crate) seconds: f64,
    /// The last run's solver report.
    pub(crate) report: GradientReport,
    /// The last run's dJ/dφ.
    pub(crate) gradient: Vec<f64>,
    /// The products' multiply-adds of the last run (the kernels count them).
    pub(crate) multiply_adds: u64,
}

/// The median of `reps` timed runs of `gradient` (after two warm-up runs), with the last run's
/// report and gradient.
fn timed(
    s: &Setup,
    reps: usize,
    mut gradient: impl FnMut(&mut [f64]) -> Result<GradientReport>,
) -> Result<GradientTiming> {
    let mut grad = vec![0.0; s.policy.params().len()];
    let mut times = Vec::with_capacity(reps);
    let mut report = GradientReport::default();
    let mut multiply_adds = 0;
    for rep in 0..reps + 2 {
        let (start, before) = (Instant::now(), timeless_core::kernels::multiply_adds());
        report = gradient(&mut grad)?;
        if rep >= 2 {
            times.push(start.elapsed().as_secs_f64());
        }
        multiply_adds = timeless_core::kernels::multiply_adds() - before;
    }
    Ok(GradientTiming { seconds: median(times), report, gradient: grad, multiply_adds })
}

/// Times `reps` gradients as the learner takes them for an affine model and a linear policy:
/// whitened (z = Lᵀx) from a basis made once (as the learner keeps it for an episode's steps),
/// each step's problem and the gradient's pull-back included. Also the basis's own seconds.
pub(crate) fn time_whitened_gradient(
    s: &Setup,
    method: &mut dyn CostGradient,
    reps: usize,
) -> Result<(GradientTiming, f64)> {
    let cost = timeless_core::cost::QuadraticCost::at_origin(s.task.q.clone(), s.task.r.clone());
    let batch = s.x0.ncols();
    let start = Instant::now();
    let basis = timeless_core::gradient::WhitenedBasis::new(&s.model, &cost)
        .ok_or_else(|| anyhow::anyhow!("the benchmark's Q is positive definite"))?;
    let basis_seconds = start.elapsed().as_secs_f64();
    let timing = timed(s, reps, |grad| {
        let problem =
            basis.problem(0.0, &s.policy, &cost, &s.x0).ok_or_else(|| anyhow::anyhow!("a linear policy"))??;
        let (model, policy, q, r) = (&*problem.model, &problem.policy, &problem.cost.q, &problem.cost.r);
        let mut closed = ClosedLoopCost::new(model, policy, q, r, batch, 1.0 / batch as f64);
        let report = method.gradient(&mut closed, &problem.x0, s.task.horizon, grad)?;
        problem.pull_back(grad);
        Ok(report)
    })?;
    Ok((timing, basis_seconds))
}

/// Times `reps` gradients of J = (1/B) Σ_b cost_b over the batch (after two warm-up runs); the
/// closed loop's setup is not timed.
pub(crate) fn time_gradient(
    s: &Setup,
    model: &AffineModel,
    method: &mut dyn CostGradient,
    reps: usize,
) -> Result<GradientTiming> {
    let batch = s.x0.ncols();
    let mut closed = ClosedLoopCost::new(model, &s.policy, &s.task.q, &s.task.r, batch, 1.0 / batch as f64);
    timed(s, reps, |grad| Ok(method.gradient(&mut closed, &s.x0, s.task.horizon, grad)?))
}
