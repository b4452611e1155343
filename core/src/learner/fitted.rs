//! What the learner fitted last besides its affine regression (one network, or an ensemble),
//! and how well it predicts new data.

use super::{one_step_changes, Method};
use crate::model::{predictions_of, AffineModel, Dynamics, Ensemble, MlpModel, Transition};

/// A neural model as fitted: one network, or an ensemble.
#[derive(Debug)]
pub(super) enum Fitted {
    /// One network (an mlp model without angles).
    Mlp(Box<MlpModel>),
    /// K members (also an mlp model on angles, K = 1).
    Ensemble(Ensemble),
}

impl Fitted {
    /// The fitted models (one, or an ensemble's members).
    pub(super) fn members(&self) -> Vec<&dyn Dynamics> {
        match self {
            Fitted::Ensemble(ensemble) => ensemble.members().iter().map(|m| m as &dyn Dynamics).collect(),
            Fitted::Mlp(mlp) => vec![&**mlp],
        }
    }
}

/// ‖ŷ − y‖ / ‖y‖ over `transitions` of the neural model if there is one, else of `affine`
/// (see [`super::Learner::prediction_error`]).
pub(super) fn prediction_error(
    fitted: Option<&Fitted>,
    affine: &AffineModel,
    method: Method,
    transitions: &[Transition],
) -> Option<f64> {
    let predicted = match fitted {
        Some(Fitted::Ensemble(ensemble)) => ensemble.mean_predictions(transitions),
        Some(Fitted::Mlp(mlp)) => predictions_of(&**mlp, transitions),
        None => predictions_of(affine, transitions),
    };
    // One-step DT's neural model predicts the change, x_{k+1} − x_k.
    let change = method == Method::Dt && fitted.is_some();
    let (mut err, mut norm) = (0.0, 0.0);
    for (tr, predicted) in transitions.iter().zip(&predicted) {
        let (target, base): (&[f64], Option<&[f64]>) = match method {
            Method::Dt => (&tr.x_next, Some(&tr.x)),
            _ => (&tr.xdot, None),
        };
        for i in 0..target.len() {
            err += (predicted[i] + if change { tr.x[i] } else { 0.0 } - target[i]).powi(2);
            norm += (target[i] - base.map_or(0.0, |b| b[i])).powi(2);
        }
    }
    (norm > 0.0).then(|| (err / norm).sqrt())
}

/// The ensemble's spread on `transitions` (of the one-step change for one-step DT), `None`
/// without two or more members.
pub(super) fn model_spread(fitted: Option<&Fitted>, method: Method, transitions: &[Transition]) -> Option<f64> {
    match fitted {
        Some(Fitted::Ensemble(ensemble)) if ensemble.members().len() > 1 => match method {
            Method::Dt => ensemble.spread(&one_step_changes(transitions)),
            _ => ensemble.spread(transitions),
        },
        _ => None,
    }
}
