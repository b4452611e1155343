//! The Rauch–Tung–Striebel smoother over one episode: the filter forward over the measurements
//! at their real timestamps, then backwards so every state is estimated from the whole episode,
//! before and after it. What a model is fitted on instead of the raw, noisy measurements (an
//! errors-in-variables fit: the states carry the sensor's noise, the smoother removes it).

use nalgebra::DVector;

use super::filter::{Belief, Ekf, Outcome, PredictionStep};
use crate::error::Result;
use crate::model::Dynamics;

/// One measurement of an episode: captured at `t`, and the control applied from `t` until the
/// next measurement's time.
#[derive(Debug, Clone, Copy)]
pub struct Measurement<'a> {
    /// The capture time.
    pub t: f64,
    /// What the sensor gave.
    pub y: &'a [f64],
    /// The control held from `t` on.
    pub u: &'a [f64],
}

/// The smoothed belief at every measurement's time (`None` where the filter skipped it: a
/// non-finite or out-of-order measurement). A reset starts a new segment: nothing is smoothed
/// across it.
pub fn smooth(ekf: &mut Ekf, model: &dyn Dynamics, measurements: &[Measurement]) -> Result<Vec<Option<Belief>>> {
    ekf.restart();
    // Forward: each used measurement's posterior, and the prediction step that led to it
    // (none at a segment's start).
    let mut forward: Vec<Option<(Belief, Option<PredictionStep>)>> = Vec::with_capacity(measurements.len());
    for m in measurements {
        let outcome = ekf.measure(model, m.t, m.y)?;
        forward.push(match (outcome, ekf.belief()) {
            (Outcome::Skipped, _) | (_, None) => None,
            (_, Some(posterior)) => Some((posterior.clone(), ekf.last_step().cloned())),
        });
        ekf.command(m.t, m.u);
    }
    // Backward: x̂ₛ(k) = x̂(k) + C (x̂ₛ(k+1) − x̂⁻(k+1)), C = P(k) Φᵀ P⁻(k+1)⁻¹.
    let mut smoothed: Vec<Option<Belief>> = vec![None; measurements.len()];
    let mut later: Option<(Belief, PredictionStep)> = None;
    for k in (0..measurements.len()).rev() {
        let Some((posterior, step)) = forward[k].take() else { continue };
        let belief = match &later {
            Some((next, next_step)) => rts_step(&posterior, next, next_step).unwrap_or(posterior),
            None => posterior,
        };
        later = step.map(|s| (belief.clone(), s));
        smoothed[k] = Some(belief);
    }
    Ok(smoothed)
}

/// One backward step from the smoothed belief `next` and the prediction that reached it.
fn rts_step(posterior: &Belief, next: &Belief, step: &PredictionStep) -> Option<Belief> {
    let gain_t = step.prior.p.clone().cholesky()?.solve(&(&step.phi * &posterior.p));
    let gain = gain_t.transpose();
    let x: DVector<f64> = &posterior.x + &gain * (&next.x - &step.prior.x);
    let p = &posterior.p + &gain * (&next.p - &step.prior.p) * gain.transpose();
    Some(Belief { t: posterior.t, x, p: (&p + p.transpose()) * 0.5 })
}
