//! Everything a run needs to estimate its state from a sensor: the sensor, the filter's
//! settings with a learned model and with the model-free prior, and the plant's kinematics.

use super::Sensor;
use super::{constant_velocity, Ekf, FilterConfig};
use crate::error::Result;
use crate::model::AffineModel;

/// How a run estimates its state: the same for the controller's filter and the learner's
/// smoother, and for every method (only the time model differs between methods).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Estimation {
    /// What is measured, and how noisily.
    pub sensor: Sensor,
    /// The filter with a learned model (its process noise: how far that model is trusted).
    pub config: FilterConfig,
    /// The process noise of the prior, per coordinate (its rates' random walk).
    pub prior_noise: Vec<f64>,
    /// The plant's kinematics: (position, rate) pairs, positioṅ = rate.
    pub rates: Vec<(usize, usize)>,
    /// Which model the learner's smoother runs with.
    #[serde(default)]
    pub smoother: SmootherModel,
    /// The learned model's process noise from its prediction error on each new episode (the
    /// learner sets `config.process_noise`), instead of the fixed value.
    #[serde(default)]
    pub adaptive_noise: bool,
}

/// The model the learner smooths an episode with before fitting on it.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SmootherModel {
    /// The model-free prior: the states follow the data and the kinematics only, so a wrong
    /// model cannot confirm itself through its own smoothed labels.
    #[default]
    Prior,
    /// The current learned model (the prior before one).
    Learned,
}

crate::named_enum!(SmootherModel, "smoother" { Prior => "prior", Learned => "learned" });

impl Estimation {
    /// A filter for m controls, with the learned model's settings or the prior's.
    pub fn filter(&self, m: usize, learned: bool) -> Result<Ekf> {
        let config = if learned {
            self.config.clone()
        } else {
            FilterConfig { process_noise: self.prior_noise.clone(), ..self.config.clone() }
        };
        Ekf::new(self.sensor.clone(), config, m)
    }

    /// The model-free prior for m controls.
    pub fn prior(&self, m: usize) -> Result<AffineModel> {
        constant_velocity(self.sensor.n(), m, &self.rates)
    }
}
