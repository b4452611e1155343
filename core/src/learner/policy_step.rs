//! The policy-learning step: N Adam steps on J estimated through the learned model.

use nalgebra::DMatrix;
use rand::Rng;

use crate::cost::QuadraticCost;
use crate::error::{CoreError, Result};
use crate::gradient::{ClosedLoopCost, CostGradient, WhitenedBasis};
use crate::model::{DampedDynamics, DiscountedStep, Dynamics, Transition};
use crate::optim::Adam;
use crate::policy::Policy;
use crate::sim::task::{InitialDistribution, TaskSpec};

pub use timeless_record::StepTally;

/// Where a policy step's model rollouts start: the task's x0 distribution, and a fraction of
/// each batch at states the plant has visited (drawn from the buffer).
///
/// A swing-up needs the second: from the task's starts alone (hanging) the policy is judged only
/// on whole swings, and it learns to balance only once its rollouts start near the top, which
/// the buffer holds as soon as a swing got there; the starts grow with what the data cover, so
/// the model is asked about nothing far from its data.
#[derive(Debug, Clone, Copy)]
pub struct StartStates<'a> {
    /// The task's x0 distribution.
    pub task: &'a InitialDistribution,
    /// Visited states to draw from.
    pub visited: &'a [Transition],
    /// The fraction of each batch drawn from `visited` (0: none; the draws of x0 are then those
    /// of the task alone).
    pub fraction: f64,
}

impl<'a> StartStates<'a> {
    /// The task's x0 distribution alone.
    pub fn task(task: &'a TaskSpec) -> Self {
        Self { task: &task.x0, visited: &[], fraction: 0.0 }
    }

    /// Fills the columns of `x0`: the last round(fraction·B) at visited states.
    pub fn fill<R: Rng>(&self, x0: &mut DMatrix<f64>, rng: &mut R) {
        self.task.fill_columns(x0, rng);
        if self.fraction > 0.0 && !self.visited.is_empty() {
            let b = x0.ncols();
            let k = ((self.fraction * b as f64).round() as usize).min(b);
            for j in b - k..b {
                let state = &self.visited[rng.random_range(0..self.visited.len())].x;
                x0.column_mut(j).copy_from_slice(state);
            }
        }
    }
}

/// One call's share of policy learning: its steps, the starts per step, and Adam's rate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepBudget {
    /// Starts per step (the batch).
    pub batch: usize,
    /// Adam steps.
    pub steps: usize,
    /// Adam's rate for these steps.
    pub lr: f64,
}

/// Runs Algorithm 3's loop (or the DT baseline's) with some [`CostGradient`], with one safeguard
/// for every method: gradient-norm clipping, backtracking when the model rollout diverges, a
/// halved step after a cost rise, and damping when the model grows without bound under the
/// policy.
pub struct PolicyStep {
    gradient: Box<dyn CostGradient + Send>,
    adam: Adam,
    grad: Vec<f64>,
    /// Steps whose gradient failed (diverging model rollouts), in total.
    pub skipped: usize,
    /// Damp the model (σ annealed → 0 over the first half of the steps) when, under the current
    /// policy, its linear part grows more than tenfold over T.
    pub anneal: bool,
    /// A one-step model of this interval (DT): its growth rate is ln ρ(F + GK)/dt and damping
    /// scales the step by e^{−σ·dt}. `None`: a model of ẋ (CT), damped by f − σx.
    pub discrete_dt: Option<f64>,
    /// The running scale of accepted gradient norms (clipping is relative to it).
    grad_scale: Option<f64>,
    /// What the last call did.
    pub last: StepTally,
    /// Further gradient evaluators with their gradient buffers: with k of them a CT batch is
    /// split into k + 1 blocks of starts, each solved on a thread of its own (its own step
    /// control), and the gradients summed ([`PolicyStep::split_batch`]).
    splits: Vec<(Box<dyn CostGradient + Send>, Vec<f64>)>,
    /// The whitened coordinates of the last affine model (kept while the model and Q stay).
    whitened: Option<WhitenedBasis>,
}

impl std::fmt::Debug for PolicyStep {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PolicyStep").field("adam_steps", &self.adam.steps()).field("skipped", &self.skipped).finish()
    }
}

/// A gradient more than this many times the running scale of accepted norms is clipped to it.
const CLIP_FACTOR: f64 = 10.0;
/// A cost more than this many times the running mean of accepted costs is a rise (batch noise
/// of 8 x0 is far smaller).
pub const RISE_FACTOR: f64 = 3.0;

impl PolicyStep {
    /// A step for a policy with `n_params` parameters.
    pub fn new(gradient: Box<dyn CostGradient + Send>, n_params: usize, lr: f64) -> Self {
        Self {
            gradient,
            adam: Adam::new(n_params, lr),
            grad: vec![0.0; n_params],
            skipped: 0,
            anneal: false,
            discrete_dt: None,
            grad_scale: None,
            last: StepTally::default(),
            splits: Vec::new(),
            whitened: None,
        }
    }

    /// Splits every CT gradient's batch into `extra.len() + 1` blocks of starts, the first on
    /// the calling thread and one on a thread per evaluator in `extra`. The blocks' rollouts
    /// are independent, so the result does not depend on the threads' timing (it does differ
    /// from one solve of the whole batch, whose step control is shared).
    pub fn split_batch(&mut self, extra: Vec<Box<dyn CostGradient + Send>>) {
        let n = self.grad.len();
        self.splits = extra.into_iter().map(|g| (g, vec![0.0; n])).collect();
    }

    /// Plans discrete steps of `dt` from now on (DT's horizon H = round(T/dt)).
    pub fn plan_with_step(&mut self, dt: f64) -> Result<()> {
        if self.discrete_dt != Some(dt) {
            self.gradient = Box::new(crate::gradient::DiscreteBptt::new(dt)?);
            self.discrete_dt = Some(dt);
        }
        Ok(())
    }

    /// The optimiser's state (a checkpoint keeps it).
    pub fn optimizer(&self) -> &Adam {
        &self.adam
    }

    /// The running gradient norm the clip is relative to (`None` before the first step).
    pub fn grad_scale(&self) -> Option<f64> {
        self.grad_scale
    }

    /// Restores the optimiser's state, the skipped count and the clip's running norm.
    pub fn restore(&mut self, adam: Adam, skipped: usize, grad_scale: Option<f64>) -> Result<()> {
        if adam.len() != self.grad.len() {
            return Err(CoreError::InvalidDimension {
                field: "checkpoint optimiser",
                reason: format!("expected {} moments, got {}", self.grad.len(), adam.len()),
            });
        }
        self.adam = adam;
        self.skipped = skipped;
        self.grad_scale = grad_scale;
        Ok(())
    }

    /// The damping σ that makes the model contract under `policy`, if it grows more than
    /// tenfold over the horizon (CT: the spectral abscissa; DT: ln ρ / dt).
    fn damping_needed(&self, model: &dyn Dynamics, policy: &dyn Policy, horizon: f64) -> Option<f64> {
        let growth = match self.discrete_dt {
            None => instability(model, policy)?,
            Some(dt) => {
                let (f, g) = model.linear_part()?;
                let (k, _) = policy.as_affine()?;
                spectral_radius(f + g * k).ln() / dt
            }
        };
        (growth * horizon > 10f64.ln()).then_some(growth + 1.0)
    }

    /// The gradient of the model cost from `x0` under the model damped by `sigma` (a discount
    /// per step for a discrete-time plan), into `self.grad`.
    fn model_gradient(
        &mut self,
        model: &dyn Dynamics,
        policy: &dyn Policy,
        task: &TaskSpec,
        x0: &DMatrix<f64>,
        sigma: f64,
    ) -> Result<crate::gradient::GradientReport> {
        if let Some(dt) = self.discrete_dt {
            let batch = x0.ncols();
            let damped = DiscountedStep { inner: model, factor: (-sigma * dt).exp() };
            let mut closed = ClosedLoopCost::for_cost(&damped, policy, &task.cost, batch, 1.0 / batch as f64);
            return self.gradient.gradient(&mut closed, x0, task.horizon, &mut self.grad);
        }
        // An affine model under a linear policy is solved in whitened coordinates (no products
        // with Q); the gradient comes back in the policy's own parameters.
        if let Some(affine) = model.as_affine_model() {
            if !self.whitened.as_ref().is_some_and(|b| b.fits(affine, &task.cost)) {
                self.whitened = WhitenedBasis::new(affine, &task.cost);
            }
        }
        // The step's problem borrows the basis while the gradient borrows `self`: the basis
        // leaves `self` for the step and comes back on every path.
        let basis = if model.as_affine_model().is_some() { self.whitened.take() } else { None };
        let whitened = basis.as_ref().and_then(|b| b.problem(sigma, policy, &task.cost, x0)).map(|problem| {
            let problem = problem?;
            let report = self.continuous_gradient(
                &*problem.model,
                0.0,
                &problem.policy,
                &problem.cost,
                &problem.x0,
                task.horizon,
            )?;
            problem.pull_back(&mut self.grad);
            Ok(report)
        });
        if basis.is_some() {
            self.whitened = basis;
        }
        match whitened {
            Some(report) => report,
            None => self.continuous_gradient(model, sigma, policy, &task.cost, x0, task.horizon),
        }
    }

    /// The continuous-time gradient of `cost` from `x0` under `model` damped by `sigma`, the
    /// batch split over the step's threads, into `self.grad`.
    fn continuous_gradient(
        &mut self,
        model: &dyn Dynamics,
        sigma: f64,
        policy: &dyn Policy,
        cost: &QuadraticCost,
        x0: &DMatrix<f64>,
        horizon: f64,
    ) -> Result<crate::gradient::GradientReport> {
        let batch = x0.ncols();
        let damped = DampedDynamics { inner: model, sigma };
        if self.splits.is_empty() || batch < 2 {
            let mut closed = ClosedLoopCost::for_cost(&damped, policy, cost, batch, 1.0 / batch as f64);
            return self.gradient.gradient(&mut closed, x0, horizon, &mut self.grad);
        }
        let parts = (self.splits.len() + 1).min(batch);
        let block = |p: usize| (p * batch / parts, (p + 1) * batch / parts);
        // Each block weighs its starts 1/batch, so the blocks' costs and gradients sum
        // to the whole batch's mean.
        let solve = |gradient: &mut Box<dyn CostGradient + Send>, (a, b): (usize, usize), grad: &mut [f64]| {
            let x = x0.columns(a, b - a).into_owned();
            let mut closed = ClosedLoopCost::for_cost(&damped, policy, cost, b - a, 1.0 / batch as f64);
            gradient.gradient(&mut closed, &x, horizon, grad)
        };
        let (first, others) = std::thread::scope(|scope| {
            let handles: Vec<_> = self.splits[..parts - 1]
                .iter_mut()
                .enumerate()
                .map(|(p, (gradient, grad))| scope.spawn(move || solve(gradient, block(p + 1), grad)))
                .collect();
            let first = solve(&mut self.gradient, block(0), &mut self.grad);
            let others: Vec<_> =
                handles.into_iter().map(|h| h.join().expect("a batch block's gradient panicked")).collect();
            (first, others)
        });
        let mut report = first?;
        for (other, (_, grad)) in others.into_iter().zip(&self.splits) {
            let other = other?;
            report.cost += other.cost;
            report.stored_bytes += other.stored_bytes;
            for (total, part) in [(&mut report.forward, other.forward), (&mut report.backward, other.backward)] {
                total.accepted += part.accepted;
                total.rejected += part.rejected;
                total.rhs_evals += part.rhs_evals;
            }
            self.grad.iter_mut().zip(grad).for_each(|(g, v)| *g += v);
        }
        Ok(report)
    }

    /// The model cost of `policy` from `x0` (the mean over its columns) by the step's own
    /// gradient evaluator, undamped; ∞ where the rollout fails. Leaves the policy as it is.
    pub fn model_cost(&mut self, model: &dyn Dynamics, policy: &dyn Policy, task: &TaskSpec, x0: &DMatrix<f64>) -> f64 {
        match self.model_gradient(model, policy, task, x0, 0.0) {
            Ok(report) if report.cost.is_finite() => report.cost,
            _ => f64::INFINITY,
        }
    }

    /// One Adam step of rate `lr` along `self.grad`, clipped to [`CLIP_FACTOR`] times the
    /// running scale of accepted norms; returns whether it was clipped.
    fn clipped_step(&mut self, policy: &mut dyn Policy, lr: f64) -> bool {
        let norm = self.grad.iter().map(|g| g * g).sum::<f64>().sqrt();
        let scale = *self.grad_scale.get_or_insert(norm);
        let clipped = norm > CLIP_FACTOR * scale && norm > 0.0;
        if clipped {
            let shrink = CLIP_FACTOR * scale / norm;
            self.grad.iter_mut().for_each(|g| *g *= shrink);
        }
        // A slow running scale: one outlier does not move it much.
        self.grad_scale = Some(0.9 * scale + 0.1 * norm.min(CLIP_FACTOR * scale));
        self.adam.lr = lr;
        self.adam.step(policy.params_mut(), &self.grad);
        clipped
    }

    /// `budget.steps` Adam steps, each on a fresh batch of starts; returns the mean model cost
    /// of the accepted steps. [`PolicyStep::last`] tells what happened.
    pub fn improve<R: Rng>(
        &mut self,
        model: &dyn Dynamics,
        policy: &mut dyn Policy,
        task: &TaskSpec,
        starts: StartStates,
        budget: StepBudget,
        rng: &mut R,
    ) -> Result<f64> {
        let StepBudget { batch, steps, lr } = budget;
        let n = policy.n_inputs();
        let mut tally = StepTally::default();
        let mut lr = lr;
        let mut x0 = DMatrix::zeros(n, batch);
        let mut total = 0.0;
        let mut used = 0usize;
        // Only a policy under which the model grows more than tenfold over the horizon is
        // annealed: a finite-horizon optimum may itself be mildly unstable.
        let mut sigma0 =
            if self.anneal { self.damping_needed(model, &*policy, task.horizon).unwrap_or(0.0) } else { 0.0 };
        let mut anneal_from = 0usize;
        let half = (steps / 2).max(1);
        // The last parameters whose cost was finite, and that cost.
        let mut good = policy.params().to_vec();
        let mut typical = f64::INFINITY;
        for i in 0..steps {
            tally.steps += 1;
            starts.fill(&mut x0, rng);
            let progress = (i - anneal_from) as f64 / half as f64;
            let sigma = sigma0 * (1.0 - progress).max(0.0);
            if sigma > 0.0 {
                tally.damped += 1;
            }
            match self.model_gradient(model, &*policy, task, &x0, sigma) {
                Ok(report) if report.cost.is_finite() && self.grad.iter().all(|g| g.is_finite()) => {
                    tally.solver_accepted += report.forward.accepted + report.backward.accepted;
                    tally.solver_rejected += report.forward.rejected + report.backward.rejected;
                    if report.cost > RISE_FACTOR * typical && sigma == 0.0 {
                        // Far above the accepted steps' typical cost (not batch noise): back
                        // halfway towards the last good parameters, with half the step.
                        tally.rises += 1;
                        for (p, g) in policy.params_mut().iter_mut().zip(&good) {
                            *p = 0.5 * (*p + g);
                        }
                        lr *= 0.5;
                        continue;
                    }
                    good.copy_from_slice(policy.params());
                    typical = if typical.is_finite() { 0.8 * typical + 0.2 * report.cost } else { report.cost };
                    tally.clipped += usize::from(self.clipped_step(policy, lr));
                    total += report.cost;
                    used += 1;
                }
                Ok(_)
                | Err(
                    CoreError::Diverged { .. }
                    | CoreError::StepSizeTooSmall { .. }
                    | CoreError::MaxStepsExceeded { .. },
                ) => {
                    self.skipped += 1;
                    tally.skipped += 1;
                    let params = policy.params_mut();
                    if params == &good[..] {
                        // The last good parameters diverge under this model: damp it from here on
                        // (the annealing schedule restarts), rather than retry the same step.
                        let needed = self.damping_needed(model, &*policy, task.horizon).unwrap_or(1.0 / task.horizon);
                        sigma0 = (2.0 * sigma.max(needed)).max(sigma0);
                        anneal_from = i + 1;
                    } else {
                        // Halfway back towards the last parameters with a finite cost.
                        for (p, g) in params.iter_mut().zip(&good) {
                            *p = 0.5 * (*p + g);
                        }
                        lr *= 0.5;
                    }
                }
                Err(e) => return Err(e),
            }
        }
        self.last = tally;
        Ok(if used > 0 { total / used as f64 } else { f64::NAN })
    }
}

/// The spectral abscissa max Re λ(Â + B̂K) of the model's linear part under an affine policy
/// (`None` when either is not affine).
pub(crate) fn instability(model: &dyn Dynamics, policy: &dyn Policy) -> Option<f64> {
    let (a, b) = model.linear_part()?;
    let (k, _) = policy.as_affine()?;
    Some(spectral_abscissa(a + b * k))
}

/// max Re λ(M) (the spectral abscissa).
pub(crate) fn spectral_abscissa(m: nalgebra::DMatrix<f64>) -> f64 {
    eigenvalue_bound(m, |l| l.re, f64::NEG_INFINITY)
}

/// max |λ(M)| (the spectral radius).
fn spectral_radius(m: nalgebra::DMatrix<f64>) -> f64 {
    eigenvalue_bound(m, |l| l.norm(), 0.0)
}

/// max over M's eigenvalues of `of(λ)`. nalgebra's default Schur iterates without bound, and on
/// some matrices never converges (it hung a learner for half an hour): its QR iterations are
/// capped here, and when they do not converge, the bound |λ| ≤ ‖M‖∞ stands in for both uses.
fn eigenvalue_bound(m: nalgebra::DMatrix<f64>, of: fn(&nalgebra::Complex<f64>) -> f64, empty: f64) -> f64 {
    if !m.iter().all(|v| v.is_finite()) {
        return f64::INFINITY;
    }
    let bound = m.row_iter().map(|r| r.iter().map(|v| v.abs()).sum::<f64>()).fold(0.0, f64::max);
    match nalgebra::Schur::try_new(m, f64::EPSILON, 10_000) {
        Some(schur) => schur.complex_eigenvalues().iter().map(of).fold(empty, f64::max),
        None => bound,
    }
}

#[cfg(test)]
mod tests {
    use super::{spectral_abscissa, CostGradient, PolicyStep, StartStates};
    use crate::model::Transition;
    use crate::sim::task::InitialDistribution;
    use nalgebra::DMatrix;
    use rand::SeedableRng;

    #[test]
    fn visited_starts_take_their_share_of_the_batch_and_none_leaves_the_task_draws_alone() {
        let task = InitialDistribution::Uniform { low: vec![3.0, -0.1], high: vec![3.2, 0.1] };
        let visited: Vec<Transition> = (0..5)
            .map(|k| Transition {
                t: 0.0,
                h: 0.02,
                x: vec![k as f64, -1.0],
                u: vec![0.0],
                xdot: vec![0.0; 2],
                x_next: vec![0.0; 2],
            })
            .collect();
        let draw = |fraction: f64| {
            let mut x0 = DMatrix::zeros(2, 8);
            let starts = StartStates { task: &task, visited: &visited, fraction };
            starts.fill(&mut x0, &mut rand_chacha::ChaCha8Rng::seed_from_u64(1));
            x0
        };
        let mut alone = DMatrix::zeros(2, 8);
        task.fill_columns(&mut alone, &mut rand_chacha::ChaCha8Rng::seed_from_u64(1));
        assert_eq!(draw(0.0), alone, "no visited starts: the task's draws, unchanged");
        let half = draw(0.5);
        assert_eq!(half.columns(0, 4), alone.columns(0, 4));
        for j in 4..8 {
            assert_eq!(half[(1, j)], -1.0, "column {j} is a visited state");
        }
        let mut x0 = DMatrix::zeros(2, 8);
        let empty = StartStates { task: &task, visited: &[], fraction: 1.0 };
        empty.fill(&mut x0, &mut rand_chacha::ChaCha8Rng::seed_from_u64(1));
        assert_eq!(x0, alone, "nothing visited yet: the task's starts");
    }

    #[test]
    fn the_spectral_abscissa_is_the_largest_real_part_and_never_hangs() {
        // Eigenvalues 0.5 ± 2i and −3.
        let m = DMatrix::from_row_slice(3, 3, &[0.5, 2.0, 0.0, -2.0, 0.5, 0.0, 0.0, 0.0, -3.0]);
        assert!((spectral_abscissa(m) - 0.5).abs() < 1e-12);
        assert_eq!(spectral_abscissa(DMatrix::from_element(2, 2, f64::NAN)), f64::INFINITY);
        // A defective, badly scaled matrix still returns (a value or the norm bound).
        let mut j = DMatrix::<f64>::zeros(64, 64);
        for i in 0..63 {
            j[(i, i + 1)] = 1e8;
        }
        j[(63, 0)] = 1e-300;
        assert!(spectral_abscissa(j).is_finite());
    }

    /// A batch split over threads gives the whole batch's cost and gradient to the solver's
    /// tolerance (each block has its own step control), the same bits on every run.
    #[test]
    fn a_split_batch_gives_the_whole_batchs_gradient() {
        use crate::gradient::AdjointGradient;
        use crate::ode::{PiController, SolveOptions, StepControl, DOPRI5};
        use crate::policy::{MlpPolicy, Policy};
        use crate::sim::plants::{FieldDynamics, Pendulum};
        use rand::SeedableRng;
        let plant = Pendulum::default();
        let task = plant.swingup_task();
        let dynamics = FieldDynamics::new(std::sync::Arc::new(plant));
        let policy = MlpPolicy::on_angles(2, 1, 8, &[true, false], 1).unwrap().bounded(vec![plant.u_max]).unwrap();
        let opts =
            || SolveOptions { tableau: &DOPRI5, control: StepControl::Adaptive(PiController::new(1e-10, 1e-12)) };
        let gradient = || -> Box<dyn CostGradient + Send> { Box::new(AdjointGradient::new(opts())) };
        let mut x0 = DMatrix::zeros(2, 8);
        task.x0.fill_columns(&mut x0, &mut rand_chacha::ChaCha8Rng::seed_from_u64(3));
        let mut whole = PolicyStep::new(gradient(), policy.params().len(), 0.01);
        let one = whole.model_gradient(&dynamics, &policy, &task, &x0, 0.0).unwrap();
        let mut split = PolicyStep::new(gradient(), policy.params().len(), 0.01);
        split.split_batch(vec![gradient(), gradient()]);
        let three = split.model_gradient(&dynamics, &policy, &task, &x0, 0.0).unwrap();
        assert!((one.cost - three.cost).abs() < 1e-7 * one.cost, "{} vs {}", one.cost, three.cost);
        let norm = whole.grad.iter().map(|g| g * g).sum::<f64>().sqrt();
        let gap = whole.grad.iter().zip(&split.grad).map(|(a, b)| (a - b).powi(2)).sum::<f64>().sqrt();
        assert!(gap < 1e-6 * norm, "gap {gap:e} of {norm:e}");
        let again = split.grad.clone();
        split.model_gradient(&dynamics, &policy, &task, &x0, 0.0).unwrap();
        assert_eq!(again, split.grad);
    }

    /// On the pendulum's true dynamics from hanging: doing nothing costs about 4·T (the chord's
    /// square is 4 at the bottom: 19.99 measured by the evaluator), and a constant full push,
    /// which holds the rod 0.5 rad off the bottom, is predicted cheaper.
    #[test]
    fn the_model_cost_is_the_closed_loop_cost_and_ranks_policies() {
        use crate::gradient::AdjointGradient;
        use crate::ode::{PiController, SolveOptions, StepControl, DOPRI5};
        use crate::policy::{LinearPolicy, Policy};
        use crate::sim::plants::{FieldDynamics, Pendulum};
        let plant = Pendulum::default();
        let task = plant.swingup_task();
        let dynamics = FieldDynamics::new(std::sync::Arc::new(plant));
        let opts = SolveOptions { tableau: &DOPRI5, control: StepControl::Adaptive(PiController::new(1e-6, 1e-9)) };
        let idle = LinearPolicy::zeros(2, 1, true).unwrap();
        let mut step = PolicyStep::new(Box::new(AdjointGradient::new(opts)), idle.params().len(), 0.01);
        let starts = crate::learner::PolicySelection::new(&task, 0);
        let idle_cost = step.model_cost(&dynamics, &idle, &task, starts.starts());
        assert!((idle_cost - 4.0 * task.horizon).abs() < 0.05 * 4.0 * task.horizon, "{idle_cost}");
        let mut push = idle.clone();
        *push.params_mut().last_mut().unwrap() = plant.u_max;
        let push_cost = step.model_cost(&dynamics, &push, &task, starts.starts());
        assert!(push_cost < idle_cost - 0.5, "{push_cost} vs {idle_cost}");
    }

    /// The step keeps the whitened basis of the last affine model: a new model (or the same
    /// one again) must give the cost a fresh step gives, not the kept model's.
    #[test]
    fn the_kept_whitened_basis_follows_the_model() {
        use crate::gradient::AdjointGradient;
        use crate::lqr::{LqrTask, RiccatiOptimum};
        use crate::model::AffineModel;
        use crate::ode::SolveOptions;
        use crate::policy::{LinearPolicy, Policy};
        let task = LqrTask::random(4, 2, 3).unwrap();
        let spec = task.task_spec(0.1).unwrap();
        let policy = LinearPolicy::from_gain(&RiccatiOptimum::solve(&task).unwrap().gain(0.0)).unwrap();
        let x0 = DMatrix::from_fn(4, 3, |i, j| (i as f64 - j as f64) * 0.3 + 0.1);
        let first = AffineModel::new(task.a.clone(), task.b.clone());
        let second = AffineModel::new(&task.a * 0.5 - DMatrix::identity(4, 4), task.b.clone());
        let fresh =
            || PolicyStep::new(Box::new(AdjointGradient::new(SolveOptions::default())), policy.params().len(), 0.01);
        let mut kept = fresh();
        let a = kept.model_cost(&first, &policy, &spec, &x0);
        let b = kept.model_cost(&second, &policy, &spec, &x0);
        assert!((a - b).abs() > 1e-3 * a, "the two models differ in cost: {a} vs {b}");
        assert_eq!(b, fresh().model_cost(&second, &policy, &spec, &x0));
        assert_eq!(a, kept.model_cost(&first, &policy, &spec, &x0));
    }
}
