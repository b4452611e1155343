//! One training of Algorithm 1 on the buffer: the model fit (affine, and the neural model if
//! any), then the method's step: CE's Riccati gain, or the policy's gradient steps on every
//! member in turn, and the selection between the new policy and the deployed one.

use std::time::Instant;

use super::fitted::Fitted;
use super::method_state::{MethodState, NeuralModel};
use super::selection::predicted_cost;
use super::{one_step_changes, Learner, Method, StepBudget, StepTally};
use crate::error::Result;
use crate::model::{AffineModel, Dynamics, Transition};
use timeless_record::TrainPhases;

impl Learner {
    /// Fits the model and improves the policy on the buffer; returns the seconds it took.
    pub fn train(&mut self) -> Result<f64> {
        let start = Instant::now();
        self.phases = TrainPhases::default();
        if let Some(known) = self.known.clone() {
            self.improve_policy(&[&*known])?;
            self.phases.policy = start.elapsed().as_secs_f64();
            self.phases.policy_steps = self.last_tally().map_or(0, |t| t.steps as u64);
            return Ok(self.phases.policy);
        }
        let model = self.fit_model()?;
        if self.config.method == Method::Ce {
            self.plan_certainty_equivalent(&model)?;
            self.phases.fit = start.elapsed().as_secs_f64();
            return Ok(self.phases.fit);
        }
        // An ensemble's members take equal shares of the steps in turn ([`crate::model::Ensemble`]).
        let fitted = self.fitted.take();
        let maps: Vec<crate::model::EulerStep> = match (&fitted, self.config.method) {
            (Some(fitted), Method::Dt) => {
                fitted.members().into_iter().map(|g| crate::model::EulerStep::new(g, 1.0)).collect()
            }
            _ => Vec::new(),
        };
        let members: Vec<&dyn Dynamics> = match &fitted {
            Some(_) if !maps.is_empty() => maps.iter().map(|g| g as &dyn Dynamics).collect(),
            Some(fitted) => fitted.members(),
            None => vec![&model],
        };
        // Under selection (of a neural model's policy) the steps train the candidate kept last
        // time, if any.
        let previous = match (&mut self.method, &fitted) {
            (MethodState::PolicySearch { selection: Some(selection), .. }, Some(_)) => {
                Some(selection.resume_candidate(&mut self.policy))
            }
            _ => None,
        };
        let fitted_at = Instant::now();
        self.phases.fit = (fitted_at - start).as_secs_f64();
        let improved = self.improve_policy(&members);
        let improved_at = Instant::now();
        self.phases.policy = (improved_at - fitted_at).as_secs_f64();
        self.phases.policy_steps = self.last_tally().map_or(0, |t| t.steps as u64);
        let euler_dt = self.step_dt().filter(|_| self.config.method == Method::DtEuler);
        if let (Some(previous), MethodState::PolicySearch { step, selection: Some(selection) }) =
            (previous, &mut self.method)
        {
            let starts = selection.judge.starts().clone();
            let task = &self.task;
            let kept = selection.keep_or_reject(&mut self.policy, previous, improved.is_ok(), |policy| {
                predicted_cost(step, &starts, task, euler_dt, &members, policy)
            });
            if kept {
                step.last.kept_previous = 1;
            }
        }
        drop(members);
        self.fitted = fitted;
        let ended = Instant::now();
        self.phases.selection = (ended - improved_at).as_secs_f64();
        improved?;
        Ok((ended - start).as_secs_f64())
    }

    /// The interval a discrete-time method plans with (`None` for CT).
    fn step_dt(&self) -> Option<f64> {
        match (self.config.method.plans_in_steps(), self.config.dt_horizon) {
            (false, _) => None,
            (true, super::DtHorizon::Nominal) => Some(self.config.intervals.dt),
            (true, super::DtHorizon::Observed) => {
                Some(super::transitions::observed_interval(self.buffer.items(), self.config.intervals.dt))
            }
        }
    }

    /// The policy step on `members` (one model, or an ensemble's members in turn).
    fn improve_policy(&mut self, members: &[&dyn Dynamics]) -> Result<()> {
        let step_dt = self.step_dt();
        match (&mut self.method, self.config.method) {
            (MethodState::PolicySearch { step, .. }, method) => {
                let lr = self.config.policy_lr / (1.0 + self.episodes as f64 / self.config.lr_decay_episodes);
                if let Some(dt) = step_dt {
                    step.plan_with_step(dt)?;
                }
                let starts = super::StartStates {
                    task: &self.task.x0,
                    visited: self.buffer.items(),
                    fraction: self.config.visited_starts,
                };
                let mut tally = StepTally::default();
                let (total, k) = (self.config.policy_steps, members.len());
                for (i, &member) in members.iter().enumerate() {
                    let steps = total / k + usize::from(i < total % k);
                    if steps == 0 {
                        continue;
                    }
                    let euler = match (method, step_dt) {
                        (Method::DtEuler, Some(dt)) => Some(crate::model::EulerStep::new(member, dt)),
                        _ => None,
                    };
                    let dynamics: &dyn Dynamics = match &euler {
                        Some(e) => e,
                        None => member,
                    };
                    step.improve(
                        dynamics,
                        &mut *self.policy,
                        &self.task,
                        starts,
                        StepBudget { batch: self.config.batch, steps, lr },
                        &mut self.rng,
                    )?;
                    tally.add(&step.last);
                }
                step.last = tally;
            }
            (MethodState::CertaintyEquivalence { .. }, _) => unreachable!("every method but CE has a policy step"),
        }
        Ok(())
    }

    /// Fits the affine model (refined by its flow with `--derivatives none`) and the neural
    /// model, if any, on the buffer; returns the affine one.
    fn fit_model(&mut self) -> Result<AffineModel> {
        let target: fn(&Transition) -> &[f64] = match self.config.method {
            Method::Dt => |tr| &tr.x_next,
            _ => |tr| &tr.xdot,
        };
        // The model is fitted where the task lives (the plant's operating region), not on a
        // fallen pole: enough samples inside it, else all of them.
        let inside: Vec<Transition> = match self.task.region {
            None => Vec::new(),
            Some(_) => self.buffer.items().iter().filter(|tr| self.task.in_region(&tr.x)).cloned().collect(),
        };
        let items = if inside.len() > self.task.n() + self.task.m() { &inside[..] } else { self.buffer.items() };
        let matching =
            self.config.derivatives == super::Derivatives::StatesOnly && self.config.method.fits_derivative();
        // The last refined model (restored with a checkpoint, so a resumed run does the same).
        let warm = matching.then(|| self.regression.state());
        let mut model = self.regression.fit_items(items, target, &mut self.rng)?;
        if let Some(warm) = warm {
            let fit = crate::model::FlowFit::default();
            self.flow_fit = Some(self.regression.refine_by_flow(items, &fit, &warm)?);
            model = self.regression.model();
        }
        match &mut self.neural {
            NeuralModel::Residual(residual) => {
                self.fitted = Some(Fitted::Mlp(Box::new(residual.fit(model.clone(), items, &mut self.rng)?)));
            }
            NeuralModel::Ensemble(ensemble) => {
                // One-step DT's neural model fits the one-step change (its map is x + g(x, u)).
                let one_step = (self.config.method == Method::Dt).then(|| one_step_changes(items));
                self.fitted =
                    Some(Fitted::Ensemble(ensemble.fit(one_step.as_deref().unwrap_or(items), &mut self.rng)?));
            }
            NeuralModel::None => {}
        }
        Ok(model)
    }

    /// CE: the Riccati gain of the fitted model (a neural one linearised at the goal).
    fn plan_certainty_equivalent(&mut self, model: &AffineModel) -> Result<()> {
        // A neural model is linearised at the goal (the origin: CE requires it there).
        let (a, b) = match &self.fitted {
            Some(fitted) => {
                let (x, u) = (vec![0.0; self.task.n()], vec![0.0; self.task.m()]);
                crate::model::mean_jacobians(&fitted.members(), &x, &u)
            }
            None => (model.wx().clone(), model.wu().clone()),
        };
        let planned = self.certainty_equivalent_gain(&a, &b)?;
        let neural = self.fitted.is_some();
        if let MethodState::CertaintyEquivalence { gain, linearisation } = &mut self.method {
            *gain = Some(planned);
            *linearisation = neural.then_some((a, b));
        }
        Ok(())
    }
}
