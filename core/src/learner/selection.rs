//! Model-based policy selection: after an episode's policy steps the new policy replaces the
//! deployed one only if the current model predicts it no worse, on a fixed set of the task's
//! starts and the mean over the ensemble's members, by the model cost the method's own policy
//! step descends (`PolicyStep::model_cost`: CT's ODE, DT's steps).
//!
//! Why: on the pendulum swing-up with midpoint labels, CT swung up within 3–8 episodes in every
//! seed but 4 of 10 runs ended at 2.0–2.6 of the reference (measured): a minibatch of 8 starts
//! and Adam can step a swinging-up policy into a basin that falls back. The selection asks the
//! model, never the plant, so it uses nothing a learner on a real robot would not have. A
//! rejected policy is kept as the candidate the next episode's steps go on from (`Learner`):
//! retraining from the deployed one repeated the same rejected steps (docs/design.md).

use nalgebra::DMatrix;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::learner::PolicyStep;
use crate::model::Dynamics;
use crate::policy::Policy;
use crate::sim::task::TaskSpec;

/// Starts the selection judges on.
pub const SELECTION_STARTS: usize = 16;

/// The fixed starts the selection predicts from.
#[derive(Debug, Clone)]
pub struct PolicySelection {
    starts: DMatrix<f64>,
}

impl PolicySelection {
    /// [`SELECTION_STARTS`] starts drawn once from the task's x0 with `seed`.
    pub fn new(task: &TaskSpec, seed: u64) -> Self {
        let mut starts = DMatrix::zeros(task.n(), SELECTION_STARTS);
        task.x0.fill_columns(&mut starts, &mut ChaCha8Rng::seed_from_u64(seed ^ 0x5e1e_c7));
        Self { starts }
    }

    /// The starts (n × [`SELECTION_STARTS`]).
    pub fn starts(&self) -> &DMatrix<f64> {
        &self.starts
    }
}

/// The selection and the policy it set aside.
#[derive(Debug)]
pub(super) struct Selection {
    /// The fixed starts it predicts from.
    pub(super) judge: PolicySelection,
    /// The policy the steps train when the selection kept the deployed one instead: training
    /// goes on from it (with its optimiser's moments) rather than from the deployed policy again.
    pub(super) candidate: Option<Box<dyn Policy>>,
}

impl Selection {
    /// Before the steps: puts the candidate kept last time (if any) in `policy`'s place for the
    /// steps to train, and returns the deployed policy they are judged against.
    pub(super) fn resume_candidate(&mut self, policy: &mut Box<dyn Policy>) -> Box<dyn Policy> {
        match self.candidate.take() {
            Some(candidate) => std::mem::replace(policy, candidate),
            None => policy.clone_box(),
        }
    }

    /// After the steps trained `policy` from `previous` (the deployed one): keeps it, unless
    /// the steps failed (`previous` is deployed again) or `predicted` (the model's cost) finds
    /// it worse than `previous`; then `previous` is deployed again and the trained policy kept
    /// as the candidate the next steps go on from. Returns whether the previous one was kept.
    pub(super) fn keep_or_reject(
        &mut self,
        policy: &mut Box<dyn Policy>,
        previous: Box<dyn Policy>,
        improved: bool,
        mut predicted: impl FnMut(&dyn Policy) -> f64,
    ) -> bool {
        if !improved {
            *policy = previous;
            return false;
        }
        if predicted(&**policy) > predicted(&*previous) {
            self.candidate = Some(std::mem::replace(policy, previous));
            return true;
        }
        false
    }
}

/// The selection's prediction of `policy`'s cost: the mean over `members` of the model cost
/// `step` descends from `starts`, through Euler steps of `euler_dt` for DT-Euler.
pub(crate) fn predicted_cost(
    step: &mut PolicyStep,
    starts: &DMatrix<f64>,
    task: &TaskSpec,
    euler_dt: Option<f64>,
    members: &[&dyn Dynamics],
    policy: &dyn Policy,
) -> f64 {
    let total: f64 = members
        .iter()
        .map(|&member| match euler_dt {
            Some(dt) => step.model_cost(&crate::model::EulerStep::new(member, dt), policy, task, starts),
            None => step.model_cost(member, policy, task, starts),
        })
        .sum();
    total / members.len().max(1) as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::plants::Pendulum;

    #[test]
    fn the_starts_are_the_tasks_and_fixed_by_the_seed() {
        let task = Pendulum::default().swingup_task();
        let (a, b, c) =
            (PolicySelection::new(&task, 1), PolicySelection::new(&task, 1), PolicySelection::new(&task, 2));
        assert_eq!(a.starts(), b.starts());
        assert_ne!(a.starts(), c.starts());
        let pi = std::f64::consts::PI;
        assert!(a.starts().column_iter().all(|x| (x[0] - pi).abs() <= 0.1 && x[1].abs() <= 0.1));
    }
}
