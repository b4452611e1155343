//! The policy-learning step: N Adam steps on J estimated through the learned model.

use nalgebra::DMatrix;
use rand::Rng;

use crate::error::{CoreError, Result};
use crate::gradient::{ClosedLoopCost, CostGradient};
use crate::model::{DampedDynamics, Dynamics};
use crate::optim::Adam;
use crate::policy::Policy;
use crate::task::TaskSpec;

/// Runs Algorithm 3's loop (or the DT baseline's) with some [`CostGradient`].
pub struct PolicyStep {
    gradient: Box<dyn CostGradient + Send>,
    adam: Adam,
    grad: Vec<f64>,
    /// Steps whose gradient failed (diverging model rollouts) and were skipped, in total.
    pub skipped: usize,
    /// Continuous-time models: anneal a damping σ → 0 over the first half of the steps when,
    /// under the current policy, the model's linear part grows more than tenfold over T.
    pub anneal: bool,
}

impl std::fmt::Debug for PolicyStep {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PolicyStep").field("adam_steps", &self.adam.steps()).field("skipped", &self.skipped).finish()
    }
}

impl PolicyStep {
    /// A step for a policy with `n_params` parameters.
    pub fn new(gradient: Box<dyn CostGradient + Send>, n_params: usize, lr: f64) -> Self {
        Self { gradient, adam: Adam::new(n_params, lr), grad: vec![0.0; n_params], skipped: 0, anneal: false }
    }

    /// The optimiser's state (a checkpoint keeps it).
    pub fn optimizer(&self) -> &Adam {
        &self.adam
    }

    /// Restores the optimiser's state and the skipped count.
    pub fn restore(&mut self, adam: Adam, skipped: usize) -> Result<()> {
        if adam.len() != self.grad.len() {
            return Err(CoreError::InvalidDimension {
                field: "checkpoint optimiser",
                reason: format!("expected {} moments, got {}", self.grad.len(), adam.len()),
            });
        }
        self.adam = adam;
        self.skipped = skipped;
        Ok(())
    }

    /// `steps` Adam steps, each on a fresh batch of x0 from the task's distribution; returns the
    /// mean model cost.
    #[allow(clippy::too_many_arguments)]
    pub fn improve<R: Rng>(
        &mut self,
        model: &dyn Dynamics,
        policy: &mut dyn Policy,
        task: &TaskSpec,
        batch: usize,
        steps: usize,
        lr: f64,
        rng: &mut R,
    ) -> Result<f64> {
        let n = policy.n_inputs();
        self.adam.lr = lr;
        let mut x0 = DMatrix::zeros(n, batch);
        let mut total = 0.0;
        let mut used = 0usize;
        // Only a policy under which the model grows more than tenfold over the horizon is
        // annealed: a finite-horizon optimum may itself be mildly unstable.
        let sigma0 = match instability(model, &*policy) {
            Some(a) if self.anneal && a * task.horizon > 10f64.ln() => a + 1.0,
            _ => 0.0,
        };
        let half = (steps / 2).max(1);
        for i in 0..steps {
            task.x0.fill_columns(&mut x0, rng);
            let damped = DampedDynamics { inner: model, sigma: sigma0 * (1.0 - i as f64 / half as f64).max(0.0) };
            let outcome = {
                let mut closed = ClosedLoopCost::for_cost(&damped, &*policy, &task.cost, batch, 1.0 / batch as f64);
                self.gradient.gradient(&mut closed, &x0, task.horizon, &mut self.grad)
            };
            match outcome {
                Ok(report) if report.cost.is_finite() && self.grad.iter().all(|g| g.is_finite()) => {
                    self.adam.step(policy.params_mut(), &self.grad);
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
                }
                Err(e) => return Err(e),
            }
        }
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

/// max Re λ(M). nalgebra's default Schur iterates without bound, and on some matrices never
/// converges (it hung a learner for half an hour): its QR iterations are capped here, and
/// when they do not converge, the bound max Re λ ≤ ‖M‖ (any induced norm) stands in for it.
pub(crate) fn spectral_abscissa(m: nalgebra::DMatrix<f64>) -> f64 {
    if !m.iter().all(|v| v.is_finite()) {
        return f64::INFINITY;
    }
    let bound = m.row_iter().map(|r| r.iter().map(|v| v.abs()).sum::<f64>()).fold(0.0, f64::max);
    match nalgebra::Schur::try_new(m, f64::EPSILON, 10_000) {
        Some(schur) => schur.complex_eigenvalues().iter().map(|l| l.re).fold(f64::NEG_INFINITY, f64::max),
        None => bound,
    }
}

#[cfg(test)]
mod tests {
    use super::spectral_abscissa;
    use nalgebra::DMatrix;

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
}
