//! Model-based policy selection: after an episode's policy steps the new policy replaces the
//! deployed one only if the current model predicts it no worse, on a fixed set of the task's
//! starts and the mean over the ensemble's members.
//!
//! Why: on the pendulum swing-up with midpoint labels, CT swung up within 3–8 episodes in every
//! seed but lost it again in 4 of 10 runs by episode 20 (final 2.0–2.6 of the reference,
//! measured): a minibatch of 8 starts and Adam can step a swinging-up policy into a basin that
//! falls back. The selection asks the model, never the plant, so it uses nothing a learner on a
//! real robot would not have.

use nalgebra::DMatrix;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::gradient::ClosedLoopCost;
use crate::model::Dynamics;
use crate::ode::{integrate, NoObserver, SolveOptions};
use crate::policy::Policy;
use crate::sim::task::TaskSpec;

/// Starts the selection judges on.
pub const SELECTION_STARTS: usize = 16;

/// The fixed starts and the solver the selection predicts with.
#[derive(Debug, Clone)]
pub struct PolicySelection {
    starts: DMatrix<f64>,
    opts: SolveOptions,
}

impl PolicySelection {
    /// [`SELECTION_STARTS`] starts drawn once from the task's x0 with `seed`, rolled out by `opts`.
    pub fn new(task: &TaskSpec, opts: SolveOptions, seed: u64) -> Self {
        let mut starts = DMatrix::zeros(task.n(), SELECTION_STARTS);
        task.x0.fill_columns(&mut starts, &mut ChaCha8Rng::seed_from_u64(seed ^ 0x5e1e_c7));
        Self { starts, opts }
    }

    /// The mean over `members` of the model cost of `policy` from the starts (∞ where a
    /// rollout fails).
    pub fn predicted_cost(&self, members: &[&dyn Dynamics], policy: &dyn Policy, task: &TaskSpec) -> f64 {
        let batch = self.starts.ncols();
        let costs = members.iter().map(|member| {
            let mut closed = ClosedLoopCost::for_cost(*member, policy, &task.cost, batch, 1.0 / batch as f64);
            let mut y = closed.initial_state(&self.starts);
            match integrate(&mut closed, &self.opts, 0.0, task.horizon, &mut y, &mut NoObserver) {
                Ok(_) => closed.cost(&y),
                Err(_) => f64::INFINITY,
            }
        });
        let total: f64 = costs.sum();
        if total.is_nan() {
            f64::INFINITY
        } else {
            total / members.len().max(1) as f64
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ode::{PiController, StepControl, DOPRI5};
    use crate::policy::LinearPolicy;
    use crate::sim::plants::{FieldDynamics, Pendulum};

    /// On the pendulum's true dynamics from hanging: doing nothing costs about 4·T (the chord's
    /// square is 4 at the bottom: 19.99 measured by the evaluator), a constant full push, which
    /// holds the rod 0.5 rad off the bottom, is predicted cheaper, and identical members
    /// predict what one does.
    #[test]
    fn the_prediction_is_the_closed_loop_cost_and_ranks_policies() {
        let plant = Pendulum::default();
        let task = plant.swingup_task();
        let opts = SolveOptions { tableau: &DOPRI5, control: StepControl::Adaptive(PiController::new(1e-6, 1e-9)) };
        let selection = PolicySelection::new(&task, opts, 0);
        let dynamics = FieldDynamics::new(std::sync::Arc::new(plant));
        let idle = LinearPolicy::zeros(2, 1, true).unwrap();
        let idle_cost = selection.predicted_cost(&[&dynamics], &idle, &task);
        assert!((idle_cost - 4.0 * task.horizon).abs() < 0.05 * 4.0 * task.horizon, "{idle_cost}");
        let mut push = idle.clone();
        *push.params_mut().last_mut().unwrap() = plant.u_max;
        let push_cost = selection.predicted_cost(&[&dynamics], &push, &task);
        assert!(push_cost < idle_cost - 0.5, "{push_cost} vs {idle_cost}");
        let twice = selection.predicted_cost(&[&dynamics, &dynamics], &push, &task);
        assert!((twice - push_cost).abs() < 1e-12);
    }
}
