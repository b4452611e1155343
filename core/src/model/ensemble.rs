//! An ensemble of K neural ODEs ẋ = f_k(x, u), each an affine-plus-MLP model on φ(x), fitted
//! on its own bootstrap resample of the same timestamped data from its own initialisation.
//!
//! The policy step minimises the mean cost over members, so a policy must do well under every
//! model the data allow and cannot exploit one member's error where data are thin. It gives
//! each member an equal share of an episode's gradient steps in turn, rather than rolling every
//! start through every member: the sum of an episode's gradients is the same in expectation, at
//! the cost of one model per step instead of K (measured on the pendulum, K = 5: 8–11 s of
//! training per episode rolling through all, against the budget of 2 s). Where the members
//! disagree, the data have not been: their spread on new data is reported each episode.

use nalgebra::{DMatrix, DMatrixView};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::{ridge_on_features, Dynamics, MlpFit, MlpModel, MlpResidual, MlpResidualState, Transition};
use crate::error::{nonzero, CoreError, Result};

/// K fitted members.
#[derive(Debug, Clone)]
pub struct Ensemble {
    members: Vec<MlpModel>,
}

impl Ensemble {
    /// The members.
    pub fn members(&self) -> &[MlpModel] {
        &self.members
    }

    /// The members' predictions of ẋ at each (x, u) of `items` (K × items × n).
    fn predictions(&self, items: &[Transition]) -> Vec<Vec<Vec<f64>>> {
        self.members.iter().map(|member| predictions_of(member, items)).collect()
    }

    /// The members' mean prediction of ẋ at each of `items`.
    pub fn mean_predictions(&self, items: &[Transition]) -> Vec<Vec<f64>> {
        let all = self.predictions(items);
        let k = all.len() as f64;
        (0..items.len())
            .map(|j| (0..self.members[0].n()).map(|i| all.iter().map(|p| p[j][i]).sum::<f64>() / k).collect())
            .collect()
    }

    /// How much the members disagree on `items`, relative to how much ẋ varies there:
    /// √(Σ_items,i Var_k f_k,i / Σ_items,i (ẋ_i − mean ẋ_i)²). 0 for one member; `None`
    /// without items.
    pub fn spread(&self, items: &[Transition]) -> Option<f64> {
        if items.is_empty() {
            return None;
        }
        let (n, k) = (self.members[0].n(), self.members.len() as f64);
        let all = self.predictions(items);
        let mut disagreement = 0.0;
        for j in 0..items.len() {
            for i in 0..n {
                let mean = all.iter().map(|p| p[j][i]).sum::<f64>() / k;
                disagreement += all.iter().map(|p| (p[j][i] - mean).powi(2)).sum::<f64>() / k;
            }
        }
        let mut variation = 0.0;
        for i in 0..n {
            let mean = items.iter().map(|tr| tr.xdot[i]).sum::<f64>() / items.len() as f64;
            variation += items.iter().map(|tr| (tr.xdot[i] - mean).powi(2)).sum::<f64>();
        }
        Some((disagreement / variation.max(f64::MIN_POSITIVE)).sqrt())
    }
}

/// The prediction f(x, u) of a single model at each (x, u) of `items`.
pub fn predictions_of(model: &dyn Dynamics, items: &[Transition]) -> Vec<Vec<f64>> {
    let n = model.n();
    let mut scratch = vec![0.0; model.scratch_len(1)];
    let mut y = DMatrix::zeros(n, 1);
    items
        .iter()
        .map(|tr| {
            let x = DMatrixView::from_slice(&tr.x, n, 1);
            let u = DMatrixView::from_slice(&tr.u, tr.u.len(), 1);
            model.forward(x, u, y.as_view_mut(), &mut scratch);
            y.as_slice().to_vec()
        })
        .collect()
}

/// Algorithm 2 for K members: each fit draws a fresh bootstrap resample per member (none for
/// a single member), fits its affine part by ridge on φ(x) and warm-starts its residual network.
#[derive(Debug, Clone)]
pub struct EnsembleFit {
    n: usize,
    m: usize,
    members: Vec<MlpResidual>,
}

impl EnsembleFit {
    /// K members on φ(x) (`periodic` marks the angles), shaped and fitted as `fit` says, each
    /// initialised from its own seed derived from `fit.seed`.
    pub fn new(k: usize, n: usize, m: usize, periodic: &[bool], fit: MlpFit) -> Result<Self> {
        nonzero("ensemble members", k)?;
        let members = (0..k as u64)
            .map(|i| {
                let seed = fit.seed ^ i.wrapping_mul(0x9e37_79b9_7f4a_7c15);
                MlpResidual::on_angles(n, m, periodic, MlpFit { seed, ..fit })
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Self { n, m, members })
    }

    /// Fits every member on `items` and returns the ensemble. The members fit on threads of
    /// their own, each from its own seed drawn from `rng` in member order, so the result does
    /// not depend on how the threads are scheduled.
    pub fn fit<R: Rng>(&mut self, items: &[Transition], rng: &mut R) -> Result<Ensemble> {
        if items.is_empty() {
            return Err(CoreError::NotEnoughData { reason: "the replay buffer is empty".into() });
        }
        let single = self.members.len() == 1;
        let seeds: Vec<u64> = self.members.iter().map(|_| rng.random()).collect();
        let (n, m) = (self.n, self.m);
        let fit_member = |residual: &mut MlpResidual, seed: u64| -> Result<MlpModel> {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let resampled: Vec<Transition>;
            let sample = if single {
                items
            } else {
                resampled = (0..items.len()).map(|_| items[rng.random_range(0..items.len())].clone()).collect();
                &resampled
            };
            let affine = ridge_on_features(sample, residual.features(), n, m)?;
            residual.fit(affine, sample, &mut rng)
        };
        let members = std::thread::scope(|scope| {
            let handles: Vec<_> = self
                .members
                .iter_mut()
                .zip(seeds)
                .map(|(residual, seed)| scope.spawn(move || fit_member(residual, seed)))
                .collect();
            handles.into_iter().map(|h| h.join().expect("a member's fit panicked")).collect::<Result<Vec<_>>>()
        })?;
        Ok(Ensemble { members })
    }

    /// The members' resumable states.
    pub fn states(&self) -> Vec<MlpResidualState> {
        self.members.iter().map(MlpResidual::state).collect()
    }

    /// Restores [`EnsembleFit::states`].
    pub fn set_states(&mut self, states: Vec<MlpResidualState>) -> Result<()> {
        if states.len() != self.members.len() {
            return Err(CoreError::InvalidDimension {
                field: "ensemble members",
                reason: format!("expected {}, got {}", self.members.len(), states.len()),
            });
        }
        for (member, state) in self.members.iter_mut().zip(states) {
            member.set_state(state)?;
        }
        Ok(())
    }
}
