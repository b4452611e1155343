//! Learner configuration: data, not code.

use crate::error::{nonzero, positive, CoreError, Result};
use crate::model::FitMethod;
use crate::ode::Tolerances;
use crate::sim::intervals::IntervalDistribution;

fn default_fit_steps() -> usize {
    500
}

fn affine() -> ModelKind {
    ModelKind::Affine
}

/// Which agent learns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// Continuous time: fit ẋ = f_θ(x, u), gradient through an ODE solve (Algorithm 3).
    Ct,
    /// Discrete-time baseline (`dt-onestep` too): fit x_{k+1} = F x_k + G u_k, BPTT through
    /// H = round(T/dt) steps.
    Dt,
    /// Discrete-time policy step on CT's model: fit ẋ exactly as CT, then BPTT through H Euler
    /// steps x_{k+1} = x_k + dt·f̂(x_k, u_k) with the sum cost (6). Differs from CT only there.
    #[serde(rename = "dt-euler")]
    DtEuler,
    /// Certainty equivalence: least-squares model, its Riccati gain, no gradient learning.
    Ce,
}

crate::named_enum!(Method, "method" { Ct => "ct", Dt => "dt" | "dt-onestep", DtEuler => "dt-euler", Ce => "ce" });

impl Method {
    /// Whether the model is one of ẋ (CT, DT-Euler, CE), not a one-step map.
    pub fn fits_derivative(self) -> bool {
        self != Self::Dt
    }

    /// Whether the policy step plans over discrete steps (DT, DT-Euler).
    pub fn plans_in_steps(self) -> bool {
        matches!(self, Self::Dt | Self::DtEuler)
    }
}

impl PolicyKind {
    /// The flag spelling: `linear`, `affine` or `mlp:H`.
    pub fn name(&self) -> String {
        match self {
            Self::Linear { bias: false } => "linear".into(),
            Self::Linear { bias: true } => "affine".into(),
            Self::Mlp { hidden } => format!("mlp:{hidden}"),
            Self::MlpTime { hidden } => format!("mlp-t:{hidden}"),
            Self::MlpBounded { hidden } => format!("mlp-bounded:{hidden}"),
            Self::TvLinear { knots } => format!("tv-linear:{knots}"),
        }
    }
}

impl std::str::FromStr for PolicyKind {
    type Err = CoreError;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "linear" => Ok(Self::Linear { bias: false }),
            "affine" => Ok(Self::Linear { bias: true }),
            other if other.starts_with("mlp-bounded:") => match other["mlp-bounded:".len()..].parse::<usize>() {
                Ok(hidden) if hidden > 0 => Ok(Self::MlpBounded { hidden }),
                _ => Err(CoreError::UnknownName {
                    field: "policy",
                    value: other.into(),
                    expected: "mlp-bounded:H with H >= 1",
                }),
            },
            other => match (
                other.strip_prefix("mlp:").map(str::parse::<usize>),
                other.strip_prefix("mlp-t:").map(str::parse::<usize>),
                other.strip_prefix("tv-linear:").map(str::parse::<usize>),
            ) {
                (Some(Ok(hidden)), _, _) if hidden > 0 => Ok(Self::Mlp { hidden }),
                (_, Some(Ok(hidden)), _) if hidden > 0 => Ok(Self::MlpTime { hidden }),
                (_, _, Some(Ok(knots))) if knots >= 2 => Ok(Self::TvLinear { knots }),
                _ => Err(CoreError::UnknownName {
                    field: "policy",
                    value: other.into(),
                    expected: "linear, affine, mlp:H, mlp-t:H or mlp-bounded:H with H >= 1, or tv-linear:K with K >= 2",
                }),
            },
        }
    }
}

/// Where the ẋ labels of a model of ẋ come from.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Derivatives {
    /// The plant's ẋ at each sample (a simulator can report it).
    #[default]
    Exact,
    /// Only timestamped states: ẋ ≈ (x_{k+1} − x_k)/h_k with the true interval, paired with the
    /// command held over it (the naive baseline).
    Fd,
    /// Only timestamped states: the same difference quotient, taken as ẋ at the interval's
    /// midpoint state (x_k + x_{k+1})/2. With the command held over the interval it is
    /// second-order in h_k where `fd`'s is first-order (the midpoint rule), which matters where
    /// the intervals vary (the bias of `fd` changes with h_k; measured on the swing-up, e = 2).
    Midpoint,
    /// Only timestamped states, fitted by matching the model's exact flow over each observed
    /// interval (command held, true h_k) to the next state; the finite-difference fit starts it.
    #[serde(rename = "none")]
    StatesOnly,
}

crate::named_enum!(Derivatives, "derivatives" { Exact => "exact", Fd => "fd", Midpoint => "midpoint", StatesOnly => "none" });

/// The horizon H of a discrete-time policy step.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DtHorizon {
    /// H = round(T/dt) with the nominal dt.
    #[default]
    Nominal,
    /// H = round(T/h̄) with h̄ the mean interval observed in the buffer.
    Observed,
}

crate::named_enum!(DtHorizon, "dt-horizon" { Nominal => "nominal", Observed => "observed" });

/// A fleet update's policy-learning work.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FleetSteps {
    /// `policy_steps` per robot episode: the policy work of that many single-robot episodes.
    #[default]
    PerRobot,
    /// `policy_steps` per update, as one robot's episode: fewer, cheaper updates, each on every
    /// robot's data; pays off where the policy steps, not the collection, take the time
    /// ((64, 8): docs/fleet.md).
    PerUpdate,
}

crate::named_enum!(FleetSteps, "fleet-steps" { PerUpdate => "per-update", PerRobot => "per-robot" });

/// How the continuous-time learner differentiates through the solve.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum GradientMethod {
    /// The continuous adjoint over checkpointed dense output.
    Adjoint,
    /// Backpropagation through the accepted solver steps.
    Backprop,
}

crate::named_enum!(GradientMethod, "gradient" { Adjoint => "adjoint", Backprop => "backprop" });

/// The policy class.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum PolicyKind {
    /// u = Kx (+ k0).
    Linear {
        /// Whether to learn an offset k0.
        bias: bool,
    },
    /// u = W2 tanh(W1 x + b1) + b2.
    Mlp {
        /// Hidden width.
        hidden: usize,
    },
    /// u = W2 tanh(W1 x + w_t·t/T + b1) + b2: the MLP with time as an input.
    MlpTime {
        /// Hidden width.
        hidden: usize,
    },
    /// u = u_max ⊙ tanh(W2 tanh(W1 x + b1) + b2): the MLP squashed into the plant's bounds.
    MlpBounded {
        /// Hidden width.
        hidden: usize,
    },
    /// u = K(t)x, K piecewise-linear on `knots` equally spaced knots over [0, T].
    TvLinear {
        /// Knots K ≥ 2.
        knots: usize,
    },
}

/// The dynamics model class.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum ModelKind {
    /// ẋ = Âx + B̂u (+ ĉ): ridge or Adam regression.
    Affine,
    /// The affine model plus a tanh-MLP residual of `hidden` units, trained by Algorithm 2 (CT only).
    Mlp {
        /// Hidden width.
        hidden: usize,
    },
    /// `members` such models, each on its own bootstrap resample and initialisation; the policy
    /// step minimises the mean cost over them (CT and DT-Euler).
    Ensemble {
        /// K.
        members: usize,
        /// Hidden width of each.
        hidden: usize,
    },
}

impl ModelKind {
    /// The flag spelling: `affine`, `mlp:H` or `ensemble:K×mlp:H`.
    pub fn name(&self) -> String {
        match self {
            Self::Affine => "affine".into(),
            Self::Mlp { hidden } => format!("mlp:{hidden}"),
            Self::Ensemble { members, hidden } => format!("ensemble:{members}×mlp:{hidden}"),
        }
    }

    /// The hidden width of a neural model (`None` for the affine one).
    pub fn hidden(&self) -> Option<usize> {
        match self {
            Self::Affine => None,
            Self::Mlp { hidden } | Self::Ensemble { hidden, .. } => Some(*hidden),
        }
    }
}

impl std::str::FromStr for ModelKind {
    type Err = CoreError;
    fn from_str(s: &str) -> Result<Self> {
        // `ensemble:K×mlp:H`, with `x` for the × a keyboard lacks.
        let ensemble = s.strip_prefix("ensemble:").and_then(|rest| {
            let (k, mlp) = rest.split_once('×').or_else(|| rest.split_once('x'))?;
            Some((k.parse::<usize>().ok()?, mlp.strip_prefix("mlp:")?.parse::<usize>().ok()?))
        });
        match (s, s.strip_prefix("mlp:").map(str::parse::<usize>), ensemble) {
            ("affine", _, _) => Ok(Self::Affine),
            (_, Some(Ok(hidden)), _) if hidden > 0 => Ok(Self::Mlp { hidden }),
            (_, _, Some((members, hidden))) if members > 0 && hidden > 0 => Ok(Self::Ensemble { members, hidden }),
            _ => Err(CoreError::UnknownName {
                field: "model",
                value: s.into(),
                expected: "affine, mlp:H or ensemble:K×mlp:H (or ensemble:Kxmlp:H) with K, H >= 1",
            }),
        }
    }
}

/// Everything a learner needs besides the environment.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LearnerConfig {
    /// The agent.
    pub method: Method,
    /// Control intervals used while collecting data (nominal dt inside).
    pub intervals: IntervalDistribution,
    /// Standard deviation of the Gaussian exploration noise added to every control.
    pub exploration_std: f64,
    /// Policy class (CT and DT).
    pub policy: PolicyKind,
    /// Model regression (CT and DT; CE always uses least squares). Default: ridge, because
    /// Adam's residual error in the one-step model F ≈ I + A·dt is amplified by 1/dt and makes
    /// the DT baseline fail for reasons unrelated to time discretisation (docs/design.md).
    pub fit: FitMethod,
    /// Whether the models learn a bias term.
    pub model_bias: bool,
    /// The dynamics model class.
    #[serde(default = "affine")]
    pub model: ModelKind,
    /// Adam steps per fit of the mlp model's residual.
    #[serde(default = "default_fit_steps")]
    pub fit_steps: usize,
    /// Policy gradient steps per episode (N_steps of Algorithm 3).
    pub policy_steps: usize,
    /// Initial states per gradient step.
    pub batch: usize,
    /// Adam learning rate of the policy.
    pub policy_lr: f64,
    /// The policy learning rate after e episodes is policy_lr / (1 + e / lr_decay_episodes).
    pub lr_decay_episodes: f64,
    /// CT: adjoint or backprop through the solver.
    pub gradient: GradientMethod,
    /// CT: solver tolerances.
    pub tolerances: Tolerances,
    /// Seed of the learner's own randomness (batches, noise, minibatches).
    pub seed: u64,
    /// DT and DT-Euler: plan with the nominal dt or the observed mean interval.
    #[serde(default)]
    pub dt_horizon: DtHorizon,
    /// Models of ẋ: exact labels, or finite differences of timestamped states.
    #[serde(default)]
    pub derivatives: Derivatives,
    /// The fraction of each policy-step batch started at visited states instead of the task's
    /// x0 ([`super::StartStates`]; 0: the task's x0 only).
    #[serde(default)]
    pub visited_starts: f64,
    /// Every method with a policy step: after each episode's steps, keep the deployed policy if
    /// the fitted neural model predicts the new one worse ([`super::PolicySelection`]), and go
    /// on training the rejected one next episode.
    #[serde(default)]
    pub select_policy: bool,
    /// CT: threads a policy step's batch is split over (1: one solve of the whole batch).
    #[serde(default = "one")]
    pub policy_threads: usize,
    /// A fleet's policy steps per update ([`LearnerConfig::for_fleet`]).
    #[serde(default)]
    pub fleet_steps: FleetSteps,
    /// With a sensor: the episode's samples are smoothed before any fit (the same estimation
    /// the environment's controller filters with).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub estimation: Option<crate::estimate::Estimation>,
}

fn one() -> usize {
    1
}

impl LearnerConfig {
    /// Defaults for `method` at nominal interval `intervals`.
    pub fn new(method: Method, intervals: IntervalDistribution) -> Self {
        Self {
            method,
            intervals,
            exploration_std: 1.0,
            policy: PolicyKind::Linear { bias: false },
            fit: FitMethod::RidgeGcv,
            model_bias: false,
            model: ModelKind::Affine,
            fit_steps: 500,
            policy_steps: 50,
            batch: 8,
            policy_lr: 0.3,
            lr_decay_episodes: 30.0,
            gradient: GradientMethod::Adjoint,
            tolerances: Tolerances::default(),
            seed: 0,
            dt_horizon: DtHorizon::Nominal,
            derivatives: Derivatives::Exact,
            visited_starts: 0.0,
            select_policy: false,
            policy_threads: 1,
            fleet_steps: FleetSteps::PerRobot,
            estimation: None,
        }
    }

    /// The defaults for `method` on `task`: [`LearnerConfig::swingup`]'s where the task is a
    /// swing-up (it declares bounds and angles), else [`LearnerConfig::new`]'s.
    pub fn for_task(method: Method, intervals: IntervalDistribution, task: &crate::sim::task::TaskSpec) -> Self {
        let swingup = task.u_max.is_some() && task.cost.periodic.iter().any(|p| *p);
        if !swingup {
            return Self::new(method, intervals);
        }
        let mut config = Self::swingup(intervals, ModelKind::Ensemble { members: 5, hidden: 32 });
        config.method = method;
        config
    }

    /// The continuous-time learner of a swing-up: a bounded network policy (32 units), a neural
    /// model of ẋ on midpoint finite differences of the states (no ẋ labels), half of each batch
    /// started at visited states, 250 policy steps at rate 0.01 per episode without decay
    /// (1000 episodes), the model-based policy selection, and solver rtol 1e-4 (the swing's
    /// rollouts need no more; it halves the solver's steps against 1e-6). Measured on the
    /// pendulum (5 seeds × 20 episodes, e = 1 and 2, docs/plants.md): 150 steps with decay over
    /// 30 episodes and left-point labels left 2–3 seeds of 5 in a slower swing (≈ 1.35 of the
    /// reference) at episode 20; rate 0.02 stuck 2 runs of 10 holding the rod off the bottom.
    pub fn swingup(intervals: IntervalDistribution, model: ModelKind) -> Self {
        let mut config = Self::new(Method::Ct, intervals);
        config.policy = PolicyKind::MlpBounded { hidden: 32 };
        config.model = model;
        config.derivatives = Derivatives::Midpoint;
        config.visited_starts = 0.5;
        config.select_policy = true;
        config.policy_threads = 2;
        config.policy_steps = 250;
        config.policy_lr = 0.01;
        config.lr_decay_episodes = 1000.0;
        config.tolerances.rtol = 1e-4;
        config
    }

    /// The learner of a fleet of `robots`: each update learns from `robots` episodes, and its
    /// learning rate decays with robot episodes (the data seen), not with updates. Its policy
    /// steps per update are `policy_steps` ([`FleetSteps::PerUpdate`]) or that times `robots`
    /// ([`FleetSteps::PerRobot`]). A fleet of one is the single robot's learner.
    pub fn for_fleet(mut self, robots: u64) -> Self {
        let robots = robots.max(1);
        if self.fleet_steps == FleetSteps::PerRobot {
            self.policy_steps *= robots as usize;
        }
        self.lr_decay_episodes /= robots as f64;
        self
    }

    /// Checks every field, naming the first bad one.
    pub fn validate(&self) -> Result<()> {
        IntervalDistribution::new(self.intervals.kind, self.intervals.dt, self.intervals.err)?;
        if !(self.exploration_std >= 0.0 && self.exploration_std.is_finite()) {
            return Err(CoreError::InvalidParameter {
                field: "exploration_std",
                value: self.exploration_std,
                reason: "must be finite and >= 0",
            });
        }
        if !(0.0..=1.0).contains(&self.visited_starts) {
            return Err(CoreError::InvalidParameter {
                field: "visited_starts",
                value: self.visited_starts,
                reason: "must be a fraction in [0, 1]",
            });
        }
        nonzero("policy_steps", self.policy_steps)?;
        nonzero("batch", self.batch)?;
        nonzero("policy_threads", self.policy_threads)?;
        positive("policy_lr", self.policy_lr)?;
        positive("lr_decay_episodes", self.lr_decay_episodes)?;
        positive("rtol", self.tolerances.rtol)?;
        positive("atol", self.tolerances.atol)?;
        if let PolicyKind::Mlp { hidden } | PolicyKind::MlpTime { hidden } | PolicyKind::MlpBounded { hidden } =
            self.policy
        {
            nonzero("hidden", hidden)?;
        }
        if let Some(hidden) = self.model.hidden() {
            nonzero("model hidden", hidden)?;
            if let ModelKind::Ensemble { members, .. } = self.model {
                nonzero("ensemble members", members)?;
            }
            if self.derivatives == Derivatives::StatesOnly {
                return Err(CoreError::UnknownName {
                    field: "derivatives",
                    value: "none".into(),
                    expected: "exact or fd with a neural model (trajectory matching fits the affine model only)",
                });
            }
        }
        Ok(())
    }
}
