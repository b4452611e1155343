//! The learner's settings as command-line flags, shared by `timeless-exp` and the learner node
//! so every setting has one name everywhere.

use timeless_core::learner::{
    Derivatives, DtHorizon, FleetSteps, GradientMethod, LearnerConfig, ModelKind, PolicyKind,
};
use timeless_core::model::FitMethod;
use timeless_core::ode::Tolerances;
use timeless_core::Result;

use crate::args::named;

/// How the model is fitted, as a flag.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum FitArg {
    /// Closed-form ridge least squares.
    Ridge,
    /// Algorithm 2's minibatch Adam.
    Adam,
}

/// `gcv` (None) or a fixed relative ridge penalty ≥ 0.
fn parse_ridge_lambda(s: &str) -> std::result::Result<RidgePenalty, String> {
    if s == "gcv" {
        return Ok(RidgePenalty(None));
    }
    match s.parse::<f64>() {
        Ok(v) if v >= 0.0 && v.is_finite() => Ok(RidgePenalty(Some(v))),
        _ => Err(format!("`{s}`: expected gcv or a number >= 0")),
    }
}

/// The ridge penalty flag: chosen by GCV (`None`) or fixed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RidgePenalty(pub Option<f64>);

fn parse_policy(s: &str) -> std::result::Result<PolicyKind, String> {
    s.parse().map_err(|e: timeless_core::CoreError| e.to_string())
}

fn parse_model(s: &str) -> std::result::Result<ModelKind, String> {
    s.parse().map_err(|e: timeless_core::CoreError| e.to_string())
}

/// The learner's settings as command-line flags (defaults: `LearnerConfig::for_task`), shared by
/// `timeless-exp` and the learner node so every setting has one name everywhere.
#[derive(Debug, Clone, clap::Args)]
pub struct LearnerArgs {
    /// Model fit: `ridge` (least squares) or `adam` (Algorithm 2's minibatch gradient descent).
    #[arg(long, value_enum, default_value = "ridge")]
    pub fit: FitArg,
    /// Ridge penalty (relative to the features' scale): `gcv` chooses it per fit by generalised
    /// cross-validation (the chosen values are reported), or a fixed value such as 1e-6.
    #[arg(long, default_value = "gcv", value_parser = parse_ridge_lambda)]
    pub ridge_lambda: RidgePenalty,
    /// Dynamics model: `affine` (ẋ = Âx + B̂u), `mlp:H` (affine plus a tanh residual of H units,
    /// trained by minibatch Adam for --fit-steps steps) or `ensemble:K×mlp:H` (also
    /// `ensemble:Kxmlp:H`: K of those, each on its own bootstrap resample; the policy step gives
    /// each an equal share of its steps). CE plans with the model linearised at the goal (the
    /// members' mean); one-step DT fits it to the one-step change x_{k+1} − x_k and plans with
    /// x + g(x, u). Networks read a plant's angles as (sin, cos). Default: affine;
    /// ensemble:5×mlp:32 on a swing-up task (bounds and angles declared).
    #[arg(long, value_parser = parse_model)]
    pub model: Option<ModelKind>,
    /// Adam steps per model fit (with --fit adam, and for the mlp model's residual).
    #[arg(long, default_value_t = 500)]
    pub fit_steps: usize,
    /// Policy gradient steps per episode (N_steps of Algorithm 3). Default: 50; 250 on a
    /// swing-up task.
    #[arg(long)]
    pub policy_steps: Option<usize>,
    /// Initial states x0 per policy gradient step.
    #[arg(long, default_value_t = 8)]
    pub batch: usize,
    /// Adam learning rate of the policy. Default: 0.3; 0.01 on a swing-up task.
    #[arg(long)]
    pub policy_lr: Option<f64>,
    /// Policy learning rate after e episodes: policy_lr / (1 + e / lr_decay_episodes).
    /// Default: 30; 1000 on a swing-up task (no decay within its budgets).
    #[arg(long)]
    pub lr_decay_episodes: Option<f64>,
    /// Standard deviation of the exploration noise added to every control while collecting.
    #[arg(long, default_value_t = 1.0)]
    pub exploration_std: f64,
    /// CT gradient: `adjoint` (continuous adjoint) or `backprop` (through the solver steps).
    #[arg(long, default_value = "adjoint", value_parser = named::<GradientMethod>())]
    pub gradient: GradientMethod,
    /// Policy class: `linear` (u = Kx), `affine` (u = Kx + k0), `mlp:H` (tanh network, H hidden
    /// units), `mlp-t:H` (the same with t/T as an input), `mlp-bounded:H` (the MLP squashed
    /// into the plant's bounds, u = u_max ⊙ tanh(…); needs a plant that declares u_max) or
    /// `tv-linear:K` (u = K(t)x, K piecewise-linear on K knots over [0, T]). Networks read a
    /// plant's angles as (sin, cos). Default: linear; mlp-bounded:32 on a swing-up task.
    #[arg(long, value_parser = parse_policy)]
    pub policy: Option<PolicyKind>,
    /// DT and DT-Euler: plan H = round(T/dt) steps of the `nominal` dt, or of the `observed`
    /// mean interval of the buffer.
    #[arg(long, default_value = "nominal", value_parser = named::<DtHorizon>())]
    pub dt_horizon: DtHorizon,
    /// Models of ẋ (CT, DT-Euler, CE): `exact` labels from the plant, or `fd`, finite differences
    /// (x_{k+1} − x_k)/h_k of timestamped states with the true interval, paired with the command
    /// held over it, or `midpoint`: the same quotient as ẋ at the midpoint state (x_k + x_{k+1})/2
    /// (second order in h_k), or `none`: timestamped states only, fitted by matching the model's
    /// exact ZOH flow over each observed interval to the next state (the affine model only).
    /// Angles are differenced the short way round. Default: exact; midpoint on a swing-up task.
    #[arg(long, value_parser = named::<Derivatives>())]
    pub derivatives: Option<Derivatives>,
    /// The fraction of each policy-step batch started at states the plant has visited (drawn
    /// from the buffer) instead of the task's x0 distribution, in [0, 1]. Default: 0; 0.5 on a
    /// swing-up task.
    #[arg(long)]
    pub visited_starts: Option<f64>,
    /// CT, DT-Euler, one-step DT: after each episode's policy steps keep the deployed policy
    /// when the fitted neural model predicts the new one worse (by the model cost the method's
    /// own step descends, from 16 fixed starts of the task, the mean over the ensemble's
    /// members); the rejected policy stays the candidate the next episode's steps go on from.
    /// Default: false; true on a swing-up task.
    #[arg(long)]
    pub select_policy: Option<bool>,
    /// CT: threads each policy step's batch is split over (each block of starts solved on its
    /// own, the gradients summed). Default: 1; 2 on a swing-up task.
    #[arg(long)]
    pub policy_threads: Option<usize>,
    /// A fleet's policy steps per update (`--robots`): per-robot (`--policy-steps` per robot
    /// episode: that many single-robot episodes' policy work) or per-update (`--policy-steps`
    /// per update, as one robot's episode: fewer, cheaper updates, each on every robot's data).
    #[arg(long, default_value = "per-robot", value_parser = named::<FleetSteps>())]
    pub fleet_steps: FleetSteps,
    /// CT solver relative tolerance. Default: 1e-6; 1e-4 on a swing-up task.
    #[arg(long)]
    pub rtol: Option<f64>,
    /// CT solver absolute tolerance.
    #[arg(long, default_value_t = 1e-8)]
    pub atol: f64,
}

impl LearnerArgs {
    /// These settings as a launch file's learner table would give them back (key with
    /// underscores, value as the flag reads it): the flags given, and every defaulted one.
    pub fn flags(&self) -> Vec<(&'static str, String)> {
        let fit = match self.fit {
            FitArg::Ridge => "ridge",
            FitArg::Adam => "adam",
        };
        let mut flags = vec![
            ("fit", fit.to_string()),
            ("ridge_lambda", self.ridge_lambda.0.map_or("gcv".into(), |v| v.to_string())),
            ("fit_steps", self.fit_steps.to_string()),
            ("batch", self.batch.to_string()),
            ("exploration_std", self.exploration_std.to_string()),
            ("gradient", self.gradient.name().to_string()),
            ("dt_horizon", self.dt_horizon.name().to_string()),
            ("fleet_steps", self.fleet_steps.name().to_string()),
            ("atol", self.atol.to_string()),
        ];
        let given = [
            ("model", self.model.map(|m| m.name())),
            ("policy_steps", self.policy_steps.map(|v| v.to_string())),
            ("policy_lr", self.policy_lr.map(|v| v.to_string())),
            ("lr_decay_episodes", self.lr_decay_episodes.map(|v| v.to_string())),
            ("policy", self.policy.map(|p| p.name())),
            ("derivatives", self.derivatives.map(|d| d.name().to_string())),
            ("visited_starts", self.visited_starts.map(|v| v.to_string())),
            ("rtol", self.rtol.map(|v| v.to_string())),
            ("select_policy", self.select_policy.map(|v| v.to_string())),
            ("policy_threads", self.policy_threads.map(|v| v.to_string())),
        ];
        flags.extend(given.into_iter().filter_map(|(key, value)| value.map(|v| (key, v))));
        flags
    }

    /// Applies these settings to a learner configuration (the flags given override it), validating
    /// each.
    pub fn apply(&self, config: &mut LearnerConfig) -> Result<()> {
        config.fit = match self.fit {
            FitArg::Ridge => match self.ridge_lambda.0 {
                Some(lambda) => FitMethod::Ridge { lambda },
                None => FitMethod::RidgeGcv,
            },
            FitArg::Adam => FitMethod::Adam { steps: self.fit_steps, batch: 256, lr: 0.01 },
        };
        config.gradient = self.gradient;
        config.dt_horizon = self.dt_horizon;
        config.fit_steps = self.fit_steps;
        config.batch = self.batch;
        config.exploration_std = self.exploration_std;
        // The task's defaults (LearnerConfig::for_task) stand unless a flag is given.
        config.derivatives = self.derivatives.unwrap_or(config.derivatives);
        config.model = self.model.unwrap_or(config.model);
        config.policy = self.policy.unwrap_or(config.policy);
        config.policy_steps = self.policy_steps.unwrap_or(config.policy_steps);
        config.policy_lr = self.policy_lr.unwrap_or(config.policy_lr);
        config.lr_decay_episodes = self.lr_decay_episodes.unwrap_or(config.lr_decay_episodes);
        config.visited_starts = self.visited_starts.unwrap_or(config.visited_starts);
        config.select_policy = self.select_policy.unwrap_or(config.select_policy);
        config.policy_threads = self.policy_threads.unwrap_or(config.policy_threads);
        config.fleet_steps = self.fleet_steps;
        config.tolerances = Tolerances { rtol: self.rtol.unwrap_or(config.tolerances.rtol), atol: self.atol };
        if let FitMethod::Adam { steps, .. } = config.fit {
            timeless_core::error::nonzero("fit_steps", steps)?;
        }
        config.validate()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Flags {
        #[command(flatten)]
        learner: LearnerArgs,
    }

    /// A launch file written from [`LearnerArgs::flags`] gives the learner node the same settings.
    #[test]
    fn flags_read_back_as_the_same_settings() {
        let given = [
            "x",
            "--policy-steps",
            "250",
            "--derivatives",
            "midpoint",
            "--model",
            "ensemble:3×mlp:16",
            "--ridge-lambda",
            "1e-6",
            "--policy",
            "mlp-bounded:16",
            "--fit",
            "adam",
            "--select-policy",
            "false",
        ];
        let first = Flags::parse_from(given).learner;
        let again: Vec<String> = std::iter::once("x".to_string())
            .chain(first.flags().into_iter().map(|(k, v)| format!("--{}={v}", k.replace('_', "-"))))
            .collect();
        let second = Flags::parse_from(again).learner;
        assert_eq!(format!("{first:?}"), format!("{second:?}"));
        assert!(first.flags().contains(&("derivatives", "midpoint".into())));
        let defaults = Flags::parse_from(["x"]).learner;
        assert!(defaults.flags().iter().all(|(k, _)| *k != "policy_steps"), "a task default is not pinned");
    }
}
