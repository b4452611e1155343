//! Step-size control: a PI controller for embedded methods, or fixed steps.

use super::Tolerances;
use crate::error::{positive, CoreError, Result};

/// A proportional–integral step-size controller (Gustafsson; Hairer's dopri5 defaults).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PiController {
    /// Error tolerances.
    pub tol: Tolerances,
    /// Weight of the previous accepted error (the "I" part).
    pub beta: f64,
    /// Safety factor on the predicted step.
    pub safety: f64,
    /// Smallest factor a step may shrink by.
    pub fac_min: f64,
    /// Largest factor a step may grow by.
    pub fac_max: f64,
    /// First step; `None` picks one from the initial derivative.
    pub h0: Option<f64>,
    /// Smallest allowed step: below it the solve fails.
    pub h_min: f64,
    /// Largest allowed step.
    pub h_max: f64,
    /// Budget of attempted steps (accepted + rejected).
    pub max_steps: usize,
    /// Measure the error on the first k components only (a seminorm, Kidger et al. 2021):
    /// the adjoint's parameter-gradient channels are pure quadratures and need no step control.
    pub norm_components: Option<usize>,
}

impl PiController {
    /// A controller with the given tolerances and default limits.
    pub fn at(tol: Tolerances) -> Self {
        Self::new(tol.rtol, tol.atol)
    }

    /// Hairer's dopri5 defaults with these tolerances.
    pub fn new(rtol: f64, atol: f64) -> Self {
        Self {
            tol: Tolerances { rtol, atol },
            beta: 0.04,
            safety: 0.9,
            fac_min: 0.2,
            fac_max: 10.0,
            h0: None,
            h_min: 1e-12,
            h_max: f64::INFINITY,
            max_steps: 100_000,
            norm_components: None,
        }
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<()> {
        positive("rtol", self.tol.rtol)?;
        positive("atol", self.tol.atol)?;
        positive("h_min", self.h_min)?;
        if self.h_max.is_nan() || self.h_max < self.h_min {
            return Err(CoreError::InvalidParameter { field: "h_max", value: self.h_max, reason: "must be >= h_min" });
        }
        if let Some(h0) = self.h0 {
            positive("h0", h0)?;
        }
        if self.max_steps == 0 {
            return Err(CoreError::InvalidDimension { field: "max_steps", reason: "must be at least 1".into() });
        }
        Ok(())
    }

    /// The factor the next step is scaled by after an accepted step with error `err`.
    pub(crate) fn accept_factor(&self, err: f64, err_prev: f64, error_order: u32) -> f64 {
        let alpha = 1.0 / (error_order as f64 + 1.0) - 0.75 * self.beta;
        let err = err.max(1e-10);
        let fac = self.safety * err.powf(-alpha) * err_prev.max(1e-4).powf(self.beta);
        fac.clamp(self.fac_min, self.fac_max)
    }

    /// The factor a rejected step is shrunk by.
    pub(crate) fn reject_factor(&self, err: f64, error_order: u32) -> f64 {
        if !err.is_finite() {
            return self.fac_min;
        }
        let alpha = 1.0 / (error_order as f64 + 1.0);
        (self.safety * err.powf(-alpha)).clamp(self.fac_min, 1.0)
    }
}

impl Default for PiController {
    fn default() -> Self {
        Self::at(Tolerances::LEARNING)
    }
}

/// How the solver chooses its steps.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum StepControl {
    /// Adaptive steps from the embedded error estimate.
    Adaptive(PiController),
    /// A fixed number of equal steps.
    Fixed {
        /// Number of steps over the interval.
        steps: usize,
    },
}

impl Default for StepControl {
    fn default() -> Self {
        StepControl::Adaptive(PiController::default())
    }
}
