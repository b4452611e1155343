//! The policy-learning step: N Adam steps on J estimated through the learned model.

use nalgebra::DMatrix;
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::error::{CoreError, Result};
use crate::gradient::{ClosedLoopCost, CostGradient};
use crate::model::AffineModel;
use crate::optim::Adam;
use crate::policy::Policy;

/// Runs Algorithm 3's loop (or the DT baseline's) with some [`CostGradient`].
pub struct PolicyStep {
    gradient: Box<dyn CostGradient + Send>,
    adam: Adam,
    grad: Vec<f64>,
    /// Steps whose gradient failed (diverging model rollouts) and were skipped, in total.
    pub skipped: usize,
}

impl std::fmt::Debug for PolicyStep {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PolicyStep").field("adam_steps", &self.adam.steps()).field("skipped", &self.skipped).finish()
    }
}

impl PolicyStep {
    /// A step for a policy with `n_params` parameters.
    pub fn new(gradient: Box<dyn CostGradient + Send>, n_params: usize, lr: f64) -> Self {
        Self { gradient, adam: Adam::new(n_params, lr), grad: vec![0.0; n_params], skipped: 0 }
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

    /// `steps` Adam steps, each on a fresh batch of x0 ~ N(0, I); returns the mean model cost.
    #[allow(clippy::too_many_arguments)]
    pub fn improve<R: Rng>(
        &mut self,
        model: &AffineModel,
        policy: &mut dyn Policy,
        q: &DMatrix<f64>,
        r: &DMatrix<f64>,
        horizon: f64,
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
        for _ in 0..steps {
            x0.iter_mut().for_each(|v| *v = StandardNormal.sample(rng));
            let outcome = {
                let mut closed = ClosedLoopCost::new(model, &*policy, q, r, batch, 1.0 / batch as f64);
                self.gradient.gradient(&mut closed, &x0, horizon, &mut self.grad)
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
