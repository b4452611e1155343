//! The learner's side of state estimation: the model its estimator predicts with, and the
//! episode's samples smoothed before any model is fitted on them (errors in variables: the
//! fit sees the smoother's states, never the raw measurements).

use super::fitted::Fitted;
use super::{Learner, Method};
use crate::error::Result;
use crate::estimate::{smooth, Estimation, Measurement};
use crate::model::{predictions_of, Dynamics, EnsembleMean, Transition};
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

impl Learner {
    /// With [`Estimation::adaptive_noise`]: the estimator's process noise from how well the
    /// model predicted this episode's (smoothed) data before it is fitted on them: per
    /// coordinate Qc = mean squared ẋ residual × the nominal dt, so a model that predicts
    /// badly is trusted little.
    pub(super) fn update_filter_noise(&mut self, transitions: &[Transition]) {
        let adaptive = self.config.estimation.as_ref().is_some_and(|e| e.adaptive_noise);
        let Some(model) = self.estimation_model().filter(|_| adaptive && !transitions.is_empty()) else { return };
        let predicted = predictions_of(model.as_ref(), transitions);
        drop(model);
        let mut squares = vec![0.0; self.task.n()];
        for (tr, p) in transitions.iter().zip(&predicted) {
            for (sum, (p, label)) in squares.iter_mut().zip(p.iter().zip(&tr.xdot)) {
                *sum += (p - label).powi(2);
            }
        }
        let (count, dt) = (transitions.len() as f64, self.config.intervals.dt);
        if let Some(estimation) = self.config.estimation.as_mut() {
            estimation.config.process_noise = squares.iter().map(|s| (s / count * dt).max(MIN_PROCESS_NOISE)).collect();
        }
    }
}

/// The floor of an adaptive process noise: a model that fits its data exactly is still not
/// trusted blindly.
const MIN_PROCESS_NOISE: f64 = 1e-6;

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
