//! The agent of Algorithm 1: its buffer, model regression, method and policy; its snapshot.
//! Training is in `train`, the episode loop in `episode`.

use nalgebra::DMatrix;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::fitted::Fitted;
use super::method_state::{MethodState, NeuralModel};
use super::selection::Selection;
use super::{GradientMethod, LearnerConfig, Method, ModelKind, PolicyKind, PolicyStep, StepTally};
use super::{LearnerSnapshot, RngState};
use crate::error::Result;
use crate::eval::Evaluate;
use crate::gradient::{AdjointGradient, BackpropGradient, CostGradient, DiscreteBptt};
use crate::lqr::CertaintyEquivalentGain;
use crate::model::{
    Dynamics, EnsembleFit, FitMethod, LinearRegression, MlpFit, MlpResidual, Prior, ReplayBuffer, Transition,
};
use crate::ode::{PiController, SolveOptions, StepControl, DOPRI5};
use crate::policy::{ControlLaw, LinearPolicy, MlpPolicy, Policy, TvLinearPolicy};
use crate::sim::task::TaskSpec;
use timeless_record::TrainPhases;

/// Knots of certainty equivalence's published time-varying gain, over [0, T].
pub const CE_KNOTS: usize = 101;

/// An agent: buffer, model regression, policy and its optimiser.
#[derive(Debug)]
pub struct Learner {
    pub(super) config: LearnerConfig,
    pub(super) task: TaskSpec,
    pub(super) buffer: ReplayBuffer,
    pub(super) regression: LinearRegression,
    /// The neural model, if the model kind has one.
    pub(super) neural: NeuralModel,
    /// The neural model fitted last (prediction error uses it).
    pub(super) fitted: Option<Fitted>,
    pub(super) policy: Box<dyn Policy>,
    /// The method's own state: the policy step (and selection), or CE's gain.
    pub(super) method: MethodState,
    pub(super) rng: ChaCha8Rng,
    pub(super) episodes: usize,
    /// What the last trajectory-matching fit did (`--derivatives none`).
    pub(super) flow_fit: Option<crate::model::FlowFitReport>,
    /// Dynamics given instead of learned (a reference trained on the true model).
    pub(super) known: Option<std::sync::Arc<dyn Dynamics>>,
    /// Where the last training's seconds went (its `prepare` is the caller's to fill).
    pub(super) phases: TrainPhases,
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
        let neural = neural_model(&config, &task)?;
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
        let method = match step {
            Some(step) => {
                let selection = config
                    .select_policy
                    .then(|| Selection { judge: super::PolicySelection::new(&task, config.seed), candidate: None });
                MethodState::PolicySearch { step, selection }
            }
            None => MethodState::CertaintyEquivalence { gain: None, linearisation: None },
        };
        let rng = ChaCha8Rng::seed_from_u64(config.seed);
        Ok(Self {
            buffer: ReplayBuffer::new(n, m),
            config,
            task,
            regression,
            neural,
            fitted: None,
            policy,
            method,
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
        match &self.method {
            MethodState::CertaintyEquivalence { gain, .. } => gain.as_ref(),
            MethodState::PolicySearch { .. } => None,
        }
    }

    /// The configuration.
    pub fn config(&self) -> &LearnerConfig {
        &self.config
    }

    /// The resumable state (with [`Learner::buffer`], everything that matters).
    pub fn snapshot(&self) -> LearnerSnapshot {
        let (candidate, linearisation) = match &self.method {
            MethodState::PolicySearch { selection, .. } => {
                (selection.as_ref().and_then(|s| s.candidate.as_ref()).map(|c| c.params().to_vec()), None)
            }
            MethodState::CertaintyEquivalence { linearisation, .. } => (None, linearisation.as_ref()),
        };
        let step = self.method.step();
        LearnerSnapshot {
            episodes: self.episodes,
            params: self.policy.params().to_vec(),
            candidate,
            optimizer: step.map(|s| s.optimizer().clone()),
            skipped: step.map_or(0, |s| s.skipped),
            grad_scale: step.and_then(PolicyStep::grad_scale),
            regression: self.regression.state(),
            residual: match &self.neural {
                NeuralModel::Residual(residual) => Some(residual.state()),
                _ => None,
            },
            ensemble: match &self.neural {
                NeuralModel::Ensemble(ensemble) => ensemble.states(),
                _ => Vec::new(),
            },
            rng: RngState::of(&self.rng),
            ce_linearisation: linearisation.map(|(a, b)| (a.as_slice().to_vec(), b.as_slice().to_vec())),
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
        let candidate = snapshot.candidate.map(|params| {
            let mut candidate = self.policy.clone_box();
            candidate.params_mut().copy_from_slice(&params);
            candidate
        });
        if let MethodState::PolicySearch { step, selection } = &mut self.method {
            if let Some(selection) = selection {
                selection.candidate = candidate;
            }
            if let Some(adam) = snapshot.optimizer {
                step.restore(adam, snapshot.skipped, snapshot.grad_scale)?;
            }
        }
        self.regression.set_state(snapshot.regression)?;
        match &mut self.neural {
            NeuralModel::Residual(residual) => {
                if let Some(state) = snapshot.residual {
                    residual.set_state(state)?;
                }
            }
            NeuralModel::Ensemble(ensemble) => ensemble.set_states(snapshot.ensemble)?,
            NeuralModel::None => {}
        }
        self.fitted = None;
        self.rng = snapshot.rng.rng();
        self.episodes = snapshot.episodes;
        let mut restored_ce = (None, None);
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
            let gain = self.certainty_equivalent_gain(&a, &b)?;
            restored_ce = (Some(gain), (self.config.model != ModelKind::Affine).then_some((a, b)));
        }
        if let MethodState::CertaintyEquivalence { gain, linearisation } = &mut self.method {
            (*gain, *linearisation) = restored_ce;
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
        match (self.config.method, self.certainty_equivalent()) {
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

    /// Where the last [`Learner::train`]'s seconds went: fit + policy + selection is its total.
    pub fn last_phases(&self) -> TrainPhases {
        self.phases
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
        self.method.step().filter(|s| s.last.steps > 0).map(|s| s.last)
    }

    /// The task the agent plans for.
    pub fn task(&self) -> &TaskSpec {
        &self.task
    }

    /// The Riccati gain over [0, T] of ẋ = Ax + Bu for the task's Q and R.
    pub(super) fn certainty_equivalent_gain(
        &self,
        a: &DMatrix<f64>,
        b: &DMatrix<f64>,
    ) -> Result<CertaintyEquivalentGain> {
        let (q, r) = (&self.task.cost.q, &self.task.cost.r);
        CertaintyEquivalentGain::new(q, r, self.task.horizon, a, b)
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

/// The neural model of the configured kind, if any; its affine part is fitted on φ(x) where the
/// plant has angles.
fn neural_model(config: &LearnerConfig, task: &TaskSpec) -> Result<NeuralModel> {
    let (n, m, periodic) = (task.n(), task.m(), &task.cost.periodic);
    let angles = periodic.iter().any(|p| *p);
    let fit = |hidden| MlpFit { hidden, steps: config.fit_steps, batch: 256, lr: 0.01, seed: config.seed };
    Ok(match config.model {
        ModelKind::Affine => NeuralModel::None,
        // One-step DT's network fits the one-step change, which only the ensemble's fit takes.
        ModelKind::Mlp { hidden } if !angles && config.method != Method::Dt => {
            NeuralModel::Residual(MlpResidual::new(n, m, fit(hidden))?)
        }
        ModelKind::Mlp { hidden } => NeuralModel::Ensemble(EnsembleFit::new(1, n, m, periodic, fit(hidden))?),
        ModelKind::Ensemble { members, hidden } => {
            NeuralModel::Ensemble(EnsembleFit::new(members, n, m, periodic, fit(hidden))?)
        }
    })
}
