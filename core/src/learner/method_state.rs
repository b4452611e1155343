//! What a learner keeps that only some methods or models have, as one enum each, so that no
//! field is valid only in some combinations of the configuration.

use nalgebra::DMatrix;

use super::selection::Selection;
use super::PolicyStep;
use crate::lqr::CertaintyEquivalentGain;
use crate::model::{EnsembleFit, MlpResidual};

/// The state of the learner's method: how it turns a model into a controller.
#[derive(Debug)]
pub(super) enum MethodState {
    /// CT, one-step DT and DT-Euler: the policy's gradient step, and with `select_policy` the
    /// selection between the new policy and the deployed one.
    PolicySearch {
        /// The policy step (its optimiser, its safeguard, its last tally).
        step: PolicyStep,
        /// The selection and its candidate (`select_policy`).
        selection: Option<Selection>,
    },
    /// CE: the Riccati gain of the fitted model.
    CertaintyEquivalence {
        /// The gain, once a model has been fitted.
        gain: Option<CertaintyEquivalentGain>,
        /// The (A, B) it planned with when its model is neural (its linearisation at the goal).
        linearisation: Option<(DMatrix<f64>, DMatrix<f64>)>,
    },
}

impl MethodState {
    /// The policy step (every method but CE).
    pub(super) fn step(&self) -> Option<&PolicyStep> {
        match self {
            Self::PolicySearch { step, .. } => Some(step),
            Self::CertaintyEquivalence { .. } => None,
        }
    }
}

/// The learner's neural model, if its model kind has one (the affine part is always fitted).
#[derive(Debug)]
pub(super) enum NeuralModel {
    /// An affine model alone.
    None,
    /// An MLP residual on the affine model (a plant without angles, CT, DT-Euler and CE).
    Residual(MlpResidual),
    /// An ensemble's members (also an mlp model on a plant with angles: one member on φ(x)).
    Ensemble(EnsembleFit),
}
