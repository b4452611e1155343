//! The episode loop of Algorithm 1: collect, fit the model, learn the policy, evaluate.

use std::time::Instant;

use nalgebra::DMatrix;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::fitted::Fitted;
use super::selection::predicted_cost;
use super::{one_step_changes, transitions_with};
use super::{GradientMethod, LearnerConfig, Method, ModelKind, PolicyKind, PolicyStep, StepTally};
use super::{LearnerSnapshot, RngState};
use crate::error::Result;
use crate::eval::Evaluate;
use crate::gradient::{AdjointGradient, BackpropGradient, CostGradient, DiscreteBptt};
use crate::lqr::CertaintyEquivalentGain;
use crate::model::{Dynamics, EnsembleFit, FitMethod, LinearRegression, MlpResidual, Prior, ReplayBuffer, Transition};
use crate::ode::{PiController, SolveOptions, StepControl, DOPRI5};
use crate::policy::{ControlLaw, LinearPolicy, MlpPolicy, Policy, TvLinearPolicy};
use crate::sim::environment::{Environment, EpisodeSeeds};
use crate::sim::task::TaskSpec;
use timeless_record::{EpisodeResult, IntervalStats, TrainPhases};

/// Knots of certainty equivalence's published time-varying gain, over [0, T].
pub const CE_KNOTS: usize = 101;

/// An agent: buffer, model regression, policy and its optimiser.
#[derive(Debug)]
pub struct Learner {
    config: LearnerConfig,
    task: TaskSpec,
    buffer: ReplayBuffer,
    regression: LinearRegression,
    residual: Option<MlpResidual>,
    /// The ensemble's members (also an mlp model on a plant with angles: one member on φ(x)).
    ensemble: Option<EnsembleFit>,
    /// The neural model fitted last (prediction error uses it).
    fitted: Option<Fitted>,
    policy: Box<dyn Policy>,
    step: Option<PolicyStep>,
    /// With `select_policy`: keeps the deployed policy when the model predicts the new one worse.
    selection: Option<super::PolicySelection>,
    /// The policy the steps train when the selection kept the deployed one instead: training
    /// goes on from it (with its optimiser's moments) rather than from the deployed policy again.
    candidate: Option<Box<dyn Policy>>,
    ce: Option<CertaintyEquivalentGain>,
    /// The (A, B) CE planned with when its model is neural (its linearisation at the goal).
    ce_linearisation: Option<(DMatrix<f64>, DMatrix<f64>)>,
    rng: ChaCha8Rng,
    episodes: usize,
    /// What the last trajectory-matching fit did (`--derivatives none`).
    flow_fit: Option<crate::model::FlowFitReport>,
    /// Dynamics given instead of learned (a reference trained on the true model).
    known: Option<std::sync::Arc<dyn Dynamics>>,
    /// Where the last training's seconds went (its `prepare` is the caller's to fill).
    phases: TrainPhases,
}

impl Learner {
    /// A fresh agent for a task whose cost, horizon and x0 distribution it knows (not its dynamics).
    pub fn new(config: LearnerConfig, task: TaskSpec) -> Result<Self> {
        config.validate()?;
        task.validate()?;
        let (n, m) = (task.n(), task.m());
        let at_origin = task.cost.x_star.iter().chain(task.cost.u_star.iter()).all(|v| *v == 0.0);
        if config.method == Method::Ce && !at_origin {
            return Err(crate::CoreError::InvalidDimension {
                field: "method",
                reason: "ce's gain u = K(t)x needs the set point at the origin".into(),
            });
        }
        let policy = initial_policy(&config, &task)?;
        // CE needs least squares; it takes the configured ridge penalty (GCV by default).
        let fit = match (config.method, config.fit) {
            (Method::Ce, FitMethod::Adam { .. }) => FitMethod::RidgeGcv,
            (_, fit) => fit,
        };
        let prior = if config.method == Method::Dt { Prior::Identity } else { Prior::Zero };
        let regression = LinearRegression::new(n, m, config.model_bias, fit, prior)?;
        // A plant with angles gets neural models on (sin θ, cos θ): an mlp model is then an
        // ensemble of one (its affine part on φ(x) too).
        let periodic = &task.cost.periodic;
        let angles = periodic.iter().any(|p| *p);
        let (residual, ensemble) = match config.model {
            ModelKind::Affine => (None, None),
            // One-step DT's network fits the one-step change, which only the ensemble's fit takes.
            ModelKind::Mlp { hidden } if !angles && config.method != Method::Dt => {
                (Some(MlpResidual::new(n, m, hidden, config.fit_steps, 256, 0.01, config.seed)?), None)
            }
            ModelKind::Mlp { hidden } => {
                (None, Some(EnsembleFit::new(1, n, m, periodic, hidden, config.fit_steps, 256, 0.01, config.seed)?))
            }
            ModelKind::Ensemble { members, hidden } => {
                let fit = EnsembleFit::new(members, n, m, periodic, hidden, config.fit_steps, 256, 0.01, config.seed)?;
                (None, Some(fit))
            }
        };
        let mut pi = PiController::new(config.tolerances.rtol, config.tolerances.atol);
        pi.max_steps = 10_000;
        let opts = SolveOptions { tableau: &DOPRI5, control: StepControl::Adaptive(pi) };
        let gradient = || -> Result<Option<Box<dyn CostGradient + Send>>> {
            Ok(match (config.method, config.gradient) {
                (Method::Ct, GradientMethod::Adjoint) => Some(Box::new(AdjointGradient::new(opts))),
                (Method::Ct, GradientMethod::Backprop) => Some(Box::new(BackpropGradient::new(opts))),
                (Method::Dt | Method::DtEuler, _) => Some(Box::new(DiscreteBptt::new(config.intervals.dt)?)),
                (Method::Ce, _) => None,
            })
        };
        let extra = match config.method {
            Method::Ct => {
                (1..config.policy_threads).filter_map(|_| gradient().transpose()).collect::<Result<Vec<_>>>()?
            }
            _ => Vec::new(),
        };
        let step = gradient()?.map(|g| {
            let mut step = PolicyStep::new(g, policy.params().len(), config.policy_lr);
            step.split_batch(extra);
            // One safeguard for every method (damping a model that blows up under the policy).
            step.anneal = true;
            step.discrete_dt = config.method.plans_in_steps().then_some(config.intervals.dt);
            step
        });
        let selection = (config.select_policy && config.method != Method::Ce)
            .then(|| super::PolicySelection::new(&task, config.seed));
        let rng = ChaCha8Rng::seed_from_u64(config.seed);
        Ok(Self {
            buffer: ReplayBuffer::new(n, m),
            config,
            task,
            regression,
            residual,
            ensemble,
            fitted: None,
            policy,
            step,
            selection,
            candidate: None,
            ce: None,
            ce_linearisation: None,
            rng,
            episodes: 0,
            flow_fit: None,
            known: None,
            phases: TrainPhases::default(),
        })
    }

    /// An agent that plans with `dynamics` instead of fitting a model (the same policy step, the
    /// same starts): how a reference is trained on a plant's true dynamics.
    pub fn with_known_dynamics(
        config: LearnerConfig,
        task: TaskSpec,
        dynamics: std::sync::Arc<dyn Dynamics>,
    ) -> Result<Self> {
        if config.method == Method::Ce {
            return Err(crate::CoreError::InvalidDimension {
                field: "method",
                reason: "known dynamics need a policy step (ct, dt-euler)".into(),
            });
        }
        let mut learner = Self::new(config, task)?;
        learner.known = Some(dynamics);
        Ok(learner)
    }

    /// The current policy (CT and DT).
    pub fn policy(&self) -> &dyn Policy {
        &*self.policy
    }

    /// CE's current gain, once a model has been fitted.
    pub fn certainty_equivalent(&self) -> Option<&CertaintyEquivalentGain> {
        self.ce.as_ref()
    }

    /// The configuration.
    pub fn config(&self) -> &LearnerConfig {
        &self.config
    }

    /// The resumable state (with [`Learner::buffer`], everything that matters).
    pub fn snapshot(&self) -> LearnerSnapshot {
        LearnerSnapshot {
            episodes: self.episodes,
            params: self.policy.params().to_vec(),
            candidate: self.candidate.as_ref().map(|c| c.params().to_vec()),
            optimizer: self.step.as_ref().map(|s| s.optimizer().clone()),
            skipped: self.step.as_ref().map_or(0, |s| s.skipped),
            grad_scale: self.step.as_ref().and_then(PolicyStep::grad_scale),
            regression: self.regression.state(),
            residual: self.residual.as_ref().map(MlpResidual::state),
            ensemble: self.ensemble.as_ref().map_or_else(Vec::new, EnsembleFit::states),
            rng: RngState::of(&self.rng),
            ce_linearisation: self
                .ce_linearisation
                .as_ref()
                .map(|(a, b)| (a.as_slice().to_vec(), b.as_slice().to_vec())),
        }
    }

    /// Continues from a snapshot and its buffer: the same calls then give bit-identical results.
    pub fn resume(&mut self, snapshot: LearnerSnapshot, transitions: Vec<Transition>) -> Result<()> {
        if snapshot.params.len() != self.policy.params().len() {
            return Err(crate::CoreError::InvalidDimension {
                field: "checkpoint params",
                reason: format!("expected {} entries, got {}", self.policy.params().len(), snapshot.params.len()),
            });
        }
        if let Some(candidate) = snapshot.candidate.as_ref().filter(|c| c.len() != snapshot.params.len()) {
            return Err(crate::CoreError::InvalidDimension {
                field: "checkpoint candidate",
                reason: format!("expected {} entries, got {}", snapshot.params.len(), candidate.len()),
            });
        }
        self.buffer = ReplayBuffer::new(self.buffer.n(), self.buffer.m());
        self.observe(transitions)?;
        self.policy.params_mut().copy_from_slice(&snapshot.params);
        self.candidate = match snapshot.candidate {
            Some(params) => {
                let mut candidate = self.policy.clone_box();
                candidate.params_mut().copy_from_slice(&params);
                Some(candidate)
            }
            None => None,
        };
        if let (Some(step), Some(adam)) = (&mut self.step, snapshot.optimizer) {
            step.restore(adam, snapshot.skipped, snapshot.grad_scale)?;
        }
        self.regression.set_state(snapshot.regression)?;
        if let (Some(residual), Some(state)) = (&mut self.residual, snapshot.residual) {
            residual.set_state(state)?;
        }
        if let Some(ensemble) = &mut self.ensemble {
            ensemble.set_states(snapshot.ensemble)?;
        }
        self.fitted = None;
        self.rng = snapshot.rng.rng();
        self.episodes = snapshot.episodes;
        self.ce = None;
        self.ce_linearisation = None;
        if self.config.method == Method::Ce && self.episodes > 0 {
            let (n, m) = (self.task.n(), self.task.m());
            let (a, b) = match snapshot.ce_linearisation {
                Some((a, b)) if a.len() == n * n && b.len() == n * m => {
                    (DMatrix::from_vec(n, n, a), DMatrix::from_vec(n, m, b))
                }
                Some(_) => {
                    return Err(crate::CoreError::InvalidDimension {
                        field: "checkpoint ce_linearisation",
                        reason: format!("expected {n}×{n} and {n}×{m} entries"),
                    })
                }
                None => {
                    let model = self.regression.model();
                    (model.wx().clone(), model.wu().clone())
                }
            };
            self.ce = Some(self.certainty_equivalent_gain(&a, &b)?);
            self.ce_linearisation = (self.config.model != ModelKind::Affine).then_some((a, b));
        }
        Ok(())
    }

    /// Marks one more episode done (for agents fed by `observe` + `train` instead of `run_episode`).
    pub fn finish_episode(&mut self) {
        self.episodes += 1;
    }

    /// The replay buffer.
    pub fn buffer(&self) -> &ReplayBuffer {
        &self.buffer
    }

    /// Episodes completed.
    pub fn episodes(&self) -> usize {
        self.episodes
    }

    /// The controller the agent publishes: its policy (CT, DT), or CE's time-varying gain at
    /// [`CE_KNOTS`] knots over [0, T] (zero before any data). What the controller applies and
    /// the plant evaluates, in process and over the wire alike.
    pub fn control_law(&self) -> ControlLaw {
        let (n, m) = (self.task.n(), self.task.m());
        match (self.config.method, &self.ce) {
            (Method::Ce, Some(ce)) => {
                let horizon = self.task.horizon;
                let knots: Vec<f64> = (0..CE_KNOTS).map(|i| horizon * i as f64 / (CE_KNOTS - 1) as f64).collect();
                let gains = knots.iter().map(|&t| ce.gain(t)).collect();
                ControlLaw::TimeVarying { knots, gains }
            }
            (Method::Ce, None) => ControlLaw::zero(n, m),
            // A time-varying gain travels and is evaluated as one (exactly, like CE's).
            _ => match self.policy.as_time_varying() {
                Some((knots, gains)) => ControlLaw::TimeVarying { knots, gains },
                None => ControlLaw::Feedback(self.policy.clone_box()),
            },
        }
    }

    /// How well the current model predicts `transitions` (new data, before it is fitted on
    /// them): ‖ŷ − y‖ / ‖y‖ over all of them, where y is ẋ (CT, CE), or for DT the one-step
    /// change x_{k+1} − x_k (its prior already predicts x_{k+1} ≈ x_k). `None` without data.
    pub fn prediction_error(&self, transitions: &[Transition]) -> Option<f64> {
        super::fitted::prediction_error(self.fitted.as_ref(), &self.regression.model(), self.config.method, transitions)
    }

    /// How much the ensemble's members disagree on `transitions` (new data, before it is fitted
    /// on them), relative to how much ẋ varies there ([`crate::model::Ensemble::spread`]); `None`
    /// without an ensemble of two or more members or before its first fit.
    pub fn model_spread(&self, transitions: &[Transition]) -> Option<f64> {
        super::fitted::model_spread(self.fitted.as_ref(), self.config.method, transitions)
    }

    /// Adds externally collected transitions (e.g. from a real plant) to the buffer.
    pub fn observe(&mut self, transitions: Vec<Transition>) -> Result<()> {
        for tr in transitions {
            self.buffer.push(tr)?;
        }
        Ok(())
    }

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
        if let Some(residual) = &mut self.residual {
            self.fitted = Some(Fitted::Mlp(Box::new(residual.fit(model.clone(), items, &mut self.rng)?)));
        }
        // One-step DT's neural model fits the one-step change (its map is x + g(x, u)).
        let one_step = (self.config.method == Method::Dt && self.ensemble.is_some()).then(|| one_step_changes(items));
        if let Some(ensemble) = &mut self.ensemble {
            self.fitted = Some(Fitted::Ensemble(ensemble.fit(one_step.as_deref().unwrap_or(items), &mut self.rng)?));
        }
        if self.config.method == Method::Ce {
            // A neural model is linearised at the goal (the origin: CE requires it there).
            let (a, b) = match &self.fitted {
                Some(fitted) => {
                    let (x, u) = (vec![0.0; self.task.n()], vec![0.0; self.task.m()]);
                    crate::model::mean_jacobians(&fitted.members(), &x, &u)
                }
                None => (model.wx().clone(), model.wu().clone()),
            };
            self.ce = Some(self.certainty_equivalent_gain(&a, &b)?);
            self.ce_linearisation = self.fitted.is_some().then_some((a, b));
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
        // Under selection the steps train the candidate kept last time, if any.
        let previous = self.selection.as_ref().and(fitted.as_ref()).map(|_| match self.candidate.take() {
            Some(candidate) => std::mem::replace(&mut self.policy, candidate),
            None => self.policy.clone_box(),
        });
        let fitted_at = Instant::now();
        self.phases.fit = (fitted_at - start).as_secs_f64();
        let improved = self.improve_policy(&members);
        let improved_at = Instant::now();
        self.phases.policy = (improved_at - fitted_at).as_secs_f64();
        self.phases.policy_steps = self.last_tally().map_or(0, |t| t.steps as u64);
        let euler_dt = self.step_dt().filter(|_| self.config.method == Method::DtEuler);
        if let (Some(previous), Some(selection), Some(step)) = (previous, &self.selection, &mut self.step) {
            let starts = selection.starts();
            if improved.is_err() {
                self.policy = previous;
            } else if predicted_cost(step, starts, &self.task, euler_dt, &members, &*self.policy)
                > predicted_cost(step, starts, &self.task, euler_dt, &members, &*previous)
            {
                self.candidate = Some(std::mem::replace(&mut self.policy, previous));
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

    /// Where the last [`Learner::train`]'s seconds went: fit + policy + selection is its total.
    pub fn last_phases(&self) -> TrainPhases {
        self.phases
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
        match (&mut self.step, self.config.method) {
            (Some(step), method) => {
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
                        self.config.batch,
                        steps,
                        lr,
                        &mut self.rng,
                    )?;
                    tally.add(&step.last);
                }
                step.last = tally;
            }
            (None, _) => unreachable!("every method but CE has a policy step"),
        }
        Ok(())
    }

    /// The true expected cost of the current controller, as `judge` scores it (continuous
    /// application).
    pub fn evaluate(&self, judge: &dyn Evaluate) -> f64 {
        judge.evaluate(&self.control_law()).cost
    }

    /// The affine part of the model fitted last (ẋ for CT and CE, x_{k+1} for DT).
    pub fn model(&self) -> crate::model::AffineModel {
        self.regression.model()
    }

    /// The ridge penalty of the last model fit (relative to the features' scale).
    pub fn ridge_lambda(&self) -> Option<f64> {
        self.regression.chosen_lambda()
    }

    /// What the last trajectory-matching model fit did (`--derivatives none` only).
    pub fn flow_fit(&self) -> Option<crate::model::FlowFitReport> {
        self.flow_fit
    }

    /// What the last policy learning did (CT and DT; `None` for CE or before any).
    pub fn last_tally(&self) -> Option<StepTally> {
        self.step.as_ref().filter(|s| s.last.steps > 0).map(|s| s.last)
    }

    /// The task the agent plans for.
    pub fn task(&self) -> &TaskSpec {
        &self.task
    }

    /// The Riccati gain over [0, T] of ẋ = Ax + Bu for the task's Q and R.
    fn certainty_equivalent_gain(&self, a: &DMatrix<f64>, b: &DMatrix<f64>) -> Result<CertaintyEquivalentGain> {
        let (q, r) = (&self.task.cost.q, &self.task.cost.r);
        CertaintyEquivalentGain::new(q, r, self.task.horizon, a, b)
    }

    /// One full episode of Algorithm 1 on the simulated `env`, collected exactly as the stack
    /// collects it in sim time (see [`Environment::rollout`]), its policy scored by `judge`.
    pub fn run_episode(
        &mut self,
        env: &mut Environment,
        judge: &dyn Evaluate,
        seeds: EpisodeSeeds,
    ) -> Result<EpisodeResult> {
        self.run_fleet_episode(env, judge, seeds, 1)
    }

    /// One episode of a fleet of `robots` on the same task: every robot runs the current policy
    /// with its own streams (`seeds.robot(i)`), and one update learns from all of their samples,
    /// as the stack's fleet does. A fleet of one is [`Self::run_episode`].
    pub fn run_fleet_episode(
        &mut self,
        env: &mut Environment,
        judge: &dyn Evaluate,
        seeds: EpisodeSeeds,
        robots: u64,
    ) -> Result<EpisodeResult> {
        let law = self.control_law();
        let (mut hs, mut samples, mut transitions) = (Vec::new(), 0, Vec::new());
        for robot in 0..robots {
            let episode = self.episodes as u64;
            let collected =
                env.rollout(seeds.robot(robot), episode, &self.config.intervals, &law, self.config.exploration_std)?;
            hs.extend(collected.windows(2).map(|w| w[1].t - w[0].t));
            samples += collected.len();
            transitions.extend(transitions_with(
                &collected,
                self.config.method,
                self.config.derivatives,
                &self.task.cost.periodic,
            ));
        }
        let prepared = Instant::now();
        let model_spread = self.model_spread(&transitions);
        self.observe(transitions)?;
        let prepare = prepared.elapsed().as_secs_f64();
        let train_seconds = self.train()?;
        let phases = TrainPhases { prepare, ..self.phases };
        let eval_cost = self.evaluate(judge);
        let outcome = EpisodeResult {
            eval_cost,
            train_seconds,
            samples: Some(samples as u64),
            intervals: Some(IntervalStats::of(&hs)),
            policy_steps: self.last_tally(),
            phases: Some(phases),
            ridge_lambda: self.regression.chosen_lambda(),
            model_fit: self.flow_fit,
            model_spread,
            ..EpisodeResult::new(self.episodes as u64)
        };
        self.episodes += 1;
        Ok(outcome)
    }
}

/// The policy a fresh learner deploys, of the configured class (zero output: u = 0 like K = 0).
fn initial_policy(config: &LearnerConfig, task: &TaskSpec) -> Result<Box<dyn Policy>> {
    // Networks read the plant's angles as (sin θ, cos θ).
    let (n, m, periodic) = (task.n(), task.m(), &task.cost.periodic);
    Ok(match config.policy {
        PolicyKind::Linear { bias } => Box::new(LinearPolicy::zeros(n, m, bias)?),
        PolicyKind::Mlp { hidden } => Box::new(MlpPolicy::with_inputs(n, m, hidden, None, periodic, config.seed)?),
        PolicyKind::MlpTime { hidden } => {
            Box::new(MlpPolicy::with_inputs(n, m, hidden, Some(task.horizon), periodic, config.seed)?)
        }
        PolicyKind::MlpBounded { hidden } => {
            let u_max = task.u_max.clone().ok_or_else(|| crate::CoreError::InvalidDimension {
                field: "policy",
                reason: "mlp-bounded:H needs a plant that declares u_max".into(),
            })?;
            Box::new(MlpPolicy::with_inputs(n, m, hidden, None, periodic, config.seed)?.bounded(u_max)?)
        }
        PolicyKind::TvLinear { knots } => Box::new(TvLinearPolicy::zeros(n, m, knots, task.horizon)?),
    })
}
