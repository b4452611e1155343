//! The learner's side of state estimation: the model its estimator predicts with, and the
//! episode's samples smoothed before any model is fitted on them (errors in variables: the
//! fit sees the smoother's states, never the raw measurements).

use super::fitted::Fitted;
use super::{Learner, Method};
use crate::error::Result;
use crate::estimate::{smooth, Estimation, Measurement};
use crate::model::{Dynamics, EnsembleMean};
use crate::sim::environment::Sample;

impl Learner {
    /// The continuous-time model the estimator predicts with: the fitted network's mean, or
    /// the affine model; `None` before any fit and for one-step DT (whose model is a map over
    /// its nominal dt, not a vector field), which then filter with the model-free prior.
    pub fn estimation_model(&self) -> Option<Box<dyn Dynamics + '_>> {
        if self.episodes == 0 || self.config.method == Method::Dt {
            return None;
        }
        if let Some(known) = &self.known {
            return Some(Box::new(EnsembleMean::new(vec![known.as_ref()])));
        }
        match &self.fitted {
            Some(fitted @ (Fitted::Ensemble(_) | Fitted::Mlp(_))) => {
                Some(Box::new(EnsembleMean::new(fitted.members())))
            }
            None => Some(Box::new(self.regression.model())),
        }
    }
}

/// Replaces each sample's state by the smoothed one (over the whole episode, at the real
/// timestamps) where it was measured; the control over [t_k, t_{k+1}) is what was in effect at
/// t_{k+1}.
pub fn smooth_samples(
    samples: &mut [Sample],
    estimation: &Estimation,
    model: Option<&dyn Dynamics>,
    m: usize,
) -> Result<()> {
    if samples.iter().any(|s| s.measured.is_none()) {
        return Ok(());
    }
    let prior = estimation.prior(m)?;
    let (model, learned): (&dyn Dynamics, bool) = match model {
        Some(model) => (model, true),
        None => (&prior, false),
    };
    let mut filter = estimation.filter(m, learned)?;
    let held: Vec<Vec<f64>> = (0..samples.len())
        .map(|k| match samples.get(k + 1) {
            Some(next) => next.u_applied.clone(),
            None => samples[k].command.clone().unwrap_or_else(|| samples[k].u_applied.clone()),
        })
        .collect();
    let measurements: Vec<Measurement> = samples
        .iter()
        .zip(&held)
        .map(|(s, u)| Measurement { t: s.t, y: s.measured.as_deref().unwrap_or(&[]), u })
        .collect();
    let smoothed = smooth(&mut filter, model, &measurements)?;
    for (sample, belief) in samples.iter_mut().zip(smoothed) {
        if let Some(belief) = belief {
            sample.x = belief.x.as_slice().to_vec();
        }
    }
    Ok(())
}
