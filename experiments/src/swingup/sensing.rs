//! The sensor a swing-up run measures through, and the estimation its controller and learner
//! share (`--sensor-noise`, `--measure`).

use anyhow::Result;
use clap::Args;
use timeless_core::estimate::{Estimation, FilterConfig, Sensor, SmootherModel};
use timeless_core::sim::task::TaskSpec;
use timeless_node::UsageError;

use super::SwingupTask;

/// Flags of the sensor and its estimator.
#[derive(Debug, Clone, Args)]
pub struct SensingArgs {
    /// σ of the sensor's Gaussian noise: one value for every measured coordinate, or one per
    /// measured coordinate, comma separated (0: exact states, no estimator).
    #[arg(long, default_value = "0", value_delimiter = ',')]
    sensor_noise: Vec<f64>,
    /// The coordinates the sensor measures, comma separated (default: all); the others are
    /// estimated.
    #[arg(long, value_delimiter = ',')]
    measure: Option<Vec<usize>>,
    /// The estimator's process noise with a learned model (units²/s on every coordinate).
    #[arg(long, default_value_t = 1e-3)]
    model_noise: f64,
    /// The estimator's process noise with a learned model taken each episode from that model's
    /// prediction error on the new data (mean squared ẋ residual × dt), not --model-noise.
    #[arg(long)]
    adaptive_noise: bool,
    /// The model-free prior's process noise on every rate (units²/s³: the squared scale of
    /// the accelerations).
    #[arg(long, default_value_t = 200.0)]
    prior_noise: f64,
    /// The model the learner smooths each episode with: `prior` (model-free, kinematics only)
    /// or `learned` (its current model).
    #[arg(long, default_value = "prior", value_parser = timeless_node::named::<SmootherModel>())]
    smoother: SmootherModel,
    /// The σ the estimator is told, as a multiple of the sensor's true σ (a datasheet that is
    /// off: 0.5 or 2 for the test).
    #[arg(long, default_value_t = 1.0)]
    declared_factor: f64,
    /// No estimator: the controller acts on, and the learner fits, the raw measurements (a full
    /// sensor with one σ only), as the stack's perception `obs_noise` does today.
    #[arg(long)]
    raw: bool,
}

impl SwingupTask {
    /// The (position, rate) pairs of its state.
    fn rates(self) -> Vec<(usize, usize)> {
        match self {
            Self::Pendulum => vec![(0, 1)],
            Self::Cartpole | Self::Acrobot => vec![(0, 2), (1, 3)],
        }
    }
}

impl SensingArgs {
    /// The sensor that measures, when the estimator is told another σ (`None`: the same).
    pub fn true_sensor(&self, estimation: &Estimation) -> Option<Sensor> {
        (self.declared_factor != 1.0).then(|| estimation.sensor.scaled(1.0 / self.declared_factor))
    }

    /// The raw measurement noise of `--raw` (`None` without it).
    pub fn raw_noise(&self) -> Result<Option<f64>> {
        if !self.raw {
            return Ok(None);
        }
        match (self.sensor_noise.as_slice(), &self.measure) {
            ([sigma], None) if sigma.is_finite() && *sigma >= 0.0 => Ok(Some(*sigma)),
            _ => Err(UsageError::new("raw", "needs one --sensor-noise σ >= 0 and every coordinate measured").into()),
        }
    }

    /// The estimation these flags ask for on `task` (`None`: exact states, as without a sensor,
    /// or raw measurements with `--raw`).
    pub fn estimation(&self, plant: SwingupTask, task: &TaskSpec) -> Result<Option<Estimation>> {
        if self.raw_noise()?.is_some() {
            return Ok(None);
        }
        let n = task.n();
        let measured = self.measure.clone().unwrap_or_else(|| (0..n).collect());
        let exact = self.sensor_noise.iter().all(|s| *s == 0.0) && measured.len() == n;
        if exact {
            return Ok(None);
        }
        let sensor = Sensor::new(n, measured, self.sensor_noise.clone(), task.cost.periodic.clone())
            .map_err(|e| UsageError::new("sensor-noise", e.to_string()))?;
        for (flag, value) in [("model-noise", self.model_noise), ("prior-noise", self.prior_noise)] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(UsageError::new(flag, format!("{value} (must be >= 0)")).into());
            }
        }
        let rates = plant.rates();
        let mut prior_noise = vec![1e-6; n];
        for (_, rate) in &rates {
            prior_noise[*rate] = self.prior_noise;
        }
        if !(self.declared_factor.is_finite() && self.declared_factor > 0.0) {
            return Err(UsageError::new("declared-factor", format!("{} (must be > 0)", self.declared_factor)).into());
        }
        let sensor = sensor.scaled(self.declared_factor);
        let config = FilterConfig::new(n, self.model_noise);
        Ok(Some(Estimation {
            sensor,
            config,
            prior_noise,
            rates,
            smoother: self.smoother,
            adaptive_noise: self.adaptive_noise,
        }))
    }
}
