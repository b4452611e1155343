//! ẋ = Wx·φ(x) + Wu·u + w0 + σ ⊙ g((z − μ)/s), z = (φ(x), u): the affine model plus a
//! one-hidden-layer tanh residual g, trained by Algorithm 2 (minibatch Adam on the residual of ẋ).
//!
//! The affine part is the ridge fit, so the MLP only learns what a linear model cannot (the
//! cart-pole's sin θ, cos θ and θ̇² terms); inputs and outputs are standardised by the data,
//! so one learning rate fits every plant's units. φ reads angles as (sin θ, cos θ)
//! ([`AngleFeatures`]; the identity on a plant without angles), which makes the model periodic in
//! them and, for a pendulum, its affine part already exact.

use nalgebra::{DMatrix, DMatrixView, DMatrixViewMut};
use rand::Rng;

use super::{AffineModel, Dynamics, Transition};
use crate::angles::AngleFeatures;
use crate::error::{nonzero, positive, CoreError, Result};
use crate::optim::Adam;
use crate::policy::{MlpPolicy, Policy};

/// The residual network's resumable state.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MlpResidualState {
    /// The network's parameters.
    pub params: Vec<f64>,
    /// Adam's moments.
    pub adam: Option<Adam>,
}

/// The affine model plus the residual network, as one [`Dynamics`].
#[derive(Debug, Clone)]
pub struct MlpModel {
    features: AngleFeatures,
    affine: AffineModel,
    net: MlpPolicy,
    z_mean: Vec<f64>,
    z_scale: Vec<f64>,
    y_scale: Vec<f64>,
}

impl MlpModel {
    /// The affine part.
    pub fn affine(&self) -> &AffineModel {
        &self.affine
    }

    /// (n, m, parameters, dim φ(x)).
    fn dims(&self) -> (usize, usize, usize, usize) {
        let n = self.affine.wx().nrows();
        let m = self.affine.wu().ncols();
        (n, m, self.net.params().len(), self.affine.wx().ncols())
    }

    /// φ(X) into `buf` (dim φ × B; a copy of X for the identity).
    fn features_of<'a>(&self, x: &DMatrixView<f64>, buf: &'a mut [f64]) -> DMatrixViewMut<'a, f64> {
        let (nf, b) = (self.dims().3, x.ncols());
        let mut phi = DMatrixViewMut::from_slice(&mut buf[..nf * b], nf, b);
        self.features.embed(x, &mut phi);
        phi
    }

    /// Standardised inputs Ẑ = (Z − μ)/s into `zn` ((dim φ + m)×B), Z = (φ(X), U).
    fn standardise(&self, phi: &DMatrixView<f64>, u: &DMatrixView<f64>, zn: &mut DMatrixViewMut<f64>) {
        let nf = phi.nrows();
        for b in 0..phi.ncols() {
            for i in 0..nf {
                zn[(i, b)] = (phi[(i, b)] - self.z_mean[i]) / self.z_scale[i];
            }
            for i in 0..u.nrows() {
                zn[(nf + i, b)] = (u[(i, b)] - self.z_mean[nf + i]) / self.z_scale[nf + i];
            }
        }
    }
}

impl Dynamics for MlpModel {
    fn n(&self) -> usize {
        self.dims().0
    }

    fn m(&self) -> usize {
        self.dims().1
    }

    fn linear_part(&self) -> Option<(&DMatrix<f64>, &DMatrix<f64>)> {
        // Linear in x only when φ is the identity.
        self.features.is_identity().then(|| self.affine.linear_part()).flatten()
    }

    fn scratch_len(&self, batch: usize) -> usize {
        let (n, m, p, nf) = self.dims();
        2 * nf * batch + 2 * (nf + m) * batch + n * batch + p + self.net.scratch_len(batch)
    }

    fn forward(&self, x: DMatrixView<f64>, u: DMatrixView<f64>, mut y: DMatrixViewMut<f64>, scratch: &mut [f64]) {
        let (n, m, _, nf) = self.dims();
        let b = x.ncols();
        let (phi_buf, rest) = scratch.split_at_mut(2 * nf * b);
        let phi = self.features_of(&x, phi_buf);
        self.affine.forward(phi.as_view(), u, y.as_view_mut(), &mut []);
        let (zn, rest) = rest.split_at_mut((nf + m) * b);
        let (g, rest) = rest.split_at_mut(n * b);
        let mut zn = DMatrixViewMut::from_slice(zn, nf + m, b);
        self.standardise(&phi.as_view(), &u, &mut zn);
        let mut g = DMatrixViewMut::from_slice(g, n, b);
        let net_scratch = &mut rest[(nf + m) * b + self.net.params().len()..];
        self.net.forward(0.0, zn.as_view(), g.as_view_mut(), net_scratch);
        for j in 0..b {
            for i in 0..n {
                y[(i, j)] += self.y_scale[i] * g[(i, j)];
            }
        }
    }

    fn vjp(
        &self,
        x: DMatrixView<f64>,
        u: DMatrixView<f64>,
        y_bar: DMatrixView<f64>,
        mut x_bar: DMatrixViewMut<f64>,
        mut u_bar: DMatrixViewMut<f64>,
        scratch: &mut [f64],
    ) {
        let (n, m, p, nf) = self.dims();
        let b = x.ncols();
        let (phi_buf, rest) = scratch.split_at_mut(nf * b);
        let (phi_bar, rest) = rest.split_at_mut(nf * b);
        let phi = self.features_of(&x, phi_buf);
        phi_bar.fill(0.0);
        let mut phi_bar = DMatrixViewMut::from_slice(phi_bar, nf, b);
        self.affine.vjp(phi.as_view(), u, y_bar, phi_bar.as_view_mut(), u_bar.as_view_mut(), &mut []);
        let (zn, rest) = rest.split_at_mut((nf + m) * b);
        let (g_bar, rest) = rest.split_at_mut(n * b);
        let (z_bar, rest) = rest.split_at_mut((nf + m) * b);
        let (p_bar, net_scratch) = rest.split_at_mut(p);
        let mut zn = DMatrixViewMut::from_slice(zn, nf + m, b);
        self.standardise(&phi.as_view(), &u, &mut zn);
        let mut g_bar = DMatrixViewMut::from_slice(g_bar, n, b);
        for j in 0..b {
            for i in 0..n {
                g_bar[(i, j)] = self.y_scale[i] * y_bar[(i, j)];
            }
        }
        z_bar.fill(0.0);
        let mut z_bar = DMatrixViewMut::from_slice(z_bar, nf + m, b);
        self.net.vjp(0.0, zn.as_view(), g_bar.as_view(), z_bar.as_view_mut(), p_bar, net_scratch);
        for j in 0..b {
            for i in 0..nf {
                phi_bar[(i, j)] += z_bar[(i, j)] / self.z_scale[i];
            }
            for i in 0..m {
                u_bar[(i, j)] += z_bar[(nf + i, j)] / self.z_scale[nf + i];
            }
        }
        self.features.pullback(&x, &phi_bar.as_view(), &mut x_bar);
    }
}

/// Algorithm 2 for the residual network: warm-started minibatch Adam on every fit.
#[derive(Debug, Clone)]
pub struct MlpResidual {
    features: AngleFeatures,
    net: MlpPolicy,
    adam: Option<Adam>,
    steps: usize,
    batch: usize,
    lr: f64,
}

/// How a residual network is shaped and fitted: its width, its Adam steps, minibatch and
/// rate, and the seed of its initial weights.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MlpFit {
    /// Hidden tanh units.
    pub hidden: usize,
    /// Adam steps per fit.
    pub steps: usize,
    /// Minibatch size.
    pub batch: usize,
    /// Adam's rate.
    pub lr: f64,
    /// The initial weights' seed.
    pub seed: u64,
}

impl MlpResidual {
    /// A network shaped and fitted as `fit` says, for states of dimension n and controls of
    /// dimension m.
    pub fn new(n: usize, m: usize, fit: MlpFit) -> Result<Self> {
        Self::on_angles(n, m, &[], fit)
    }

    /// [`MlpResidual::new`] on φ(x), the coordinates `periodic` marks read as (sin θ, cos θ);
    /// its fit then takes an affine model on φ(x) (as [`super::ridge_on_features`] fits).
    pub fn on_angles(n: usize, m: usize, periodic: &[bool], fit: MlpFit) -> Result<Self> {
        let MlpFit { hidden, steps, batch, lr, seed } = fit;
        nonzero("model hidden", hidden)?;
        nonzero("fit_steps", steps)?;
        nonzero("fit_batch", batch)?;
        positive("fit_lr", lr)?;
        let features = AngleFeatures::new(periodic);
        let inputs = features.dim(n);
        let mut net = MlpPolicy::new(inputs + m, n, hidden, seed ^ 0x6d6f_6465_6c21)?;
        // A random output layer too: the policy's zero output layer would start at a saddle.
        let len = net.params().len();
        let out_start = len - n - n * hidden;
        let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(seed);
        for w in &mut net.params_mut()[out_start..len - n] {
            *w = (rng.random::<f64>() - 0.5) * 2.0 / (hidden as f64).sqrt();
        }
        Ok(Self { features, net, adam: None, steps, batch, lr })
    }

    /// The input map φ.
    pub fn features(&self) -> &AngleFeatures {
        &self.features
    }

    /// The resumable state.
    pub fn state(&self) -> MlpResidualState {
        MlpResidualState { params: self.net.params().to_vec(), adam: self.adam.clone() }
    }

    /// Restores [`MlpResidual::state`].
    pub fn set_state(&mut self, state: MlpResidualState) -> Result<()> {
        if state.params.len() != self.net.params().len() {
            return Err(CoreError::InvalidDimension {
                field: "model params",
                reason: format!("expected {}, got {}", self.net.params().len(), state.params.len()),
            });
        }
        self.net.params_mut().copy_from_slice(&state.params);
        self.adam = state.adam;
        Ok(())
    }

    /// Fits the residual ẋ − affine(φ(x), u) on `items` and returns the combined model.
    pub fn fit<R: Rng>(&mut self, affine: AffineModel, items: &[Transition], rng: &mut R) -> Result<MlpModel> {
        if items.is_empty() {
            return Err(CoreError::NotEnoughData { reason: "the replay buffer is empty".into() });
        }
        let (n, m) = (affine.wx().nrows(), affine.wu().ncols());
        let nf = self.features.dim(n);
        if affine.wx().ncols() != nf {
            return Err(CoreError::InvalidDimension {
                field: "mlp model affine part",
                reason: format!("Wx has {} columns, φ(x) has {nf} entries", affine.wx().ncols()),
            });
        }
        let features = &self.features;
        let phi_of = |x: &[f64]| {
            let mut phi = DMatrix::zeros(nf, 1);
            features.embed(&DMatrixView::from_slice(x, n, 1), &mut phi.as_view_mut());
            phi
        };
        let z_of = |tr: &Transition| phi_of(&tr.x).iter().chain(&tr.u).copied().collect::<Vec<f64>>();
        let residual_of = |tr: &Transition| {
            let pred = affine.wx() * phi_of(&tr.x).column(0)
                + affine.wu() * nalgebra::DVector::from_column_slice(&tr.u)
                + affine.bias();
            tr.xdot.iter().zip(pred.iter()).map(|(a, b)| a - b).collect::<Vec<f64>>()
        };
        let inputs: Vec<Vec<f64>> = items.iter().map(z_of).collect();
        let (z_mean, z_scale) = moments(inputs.iter().cloned(), nf + m);
        let residuals: Vec<Vec<f64>> = items.iter().map(residual_of).collect();
        let (_, y_scale) = moments(residuals.iter().cloned(), n);
        let model =
            MlpModel { features: self.features.clone(), affine, net: self.net.clone(), z_mean, z_scale, y_scale };
        let mut adam = self.adam.take().unwrap_or_else(|| Adam::new(self.net.params().len(), self.lr));
        let bsz = self.batch.min(items.len()).max(1);
        let mut zn = DMatrix::zeros(nf + m, bsz);
        let mut target = DMatrix::zeros(n, bsz);
        let mut out = DMatrix::zeros(n, bsz);
        let mut out_bar = DMatrix::zeros(n, bsz);
        let mut z_bar = DMatrix::zeros(nf + m, bsz);
        let mut grad = vec![0.0; self.net.params().len()];
        let mut scratch = vec![0.0; self.net.scratch_len(bsz)];
        for step in 0..self.steps {
            for j in 0..bsz {
                let k = rng.random_range(0..items.len());
                let z = &inputs[k];
                for i in 0..nf + m {
                    zn[(i, j)] = (z[i] - model.z_mean[i]) / model.z_scale[i];
                }
                for i in 0..n {
                    target[(i, j)] = residuals[k][i] / model.y_scale[i];
                }
            }
            self.net.forward(0.0, zn.as_view(), out.as_view_mut(), &mut scratch);
            out_bar.copy_from(&out);
            out_bar -= &target;
            out_bar *= 2.0 / bsz as f64;
            grad.fill(0.0);
            z_bar.fill(0.0);
            self.net.vjp(0.0, zn.as_view(), out_bar.as_view(), z_bar.as_view_mut(), &mut grad, &mut scratch);
            let progress = step as f64 / self.steps as f64;
            adam.lr = self.lr * (0.01 + 0.99 * 0.5 * (1.0 + (std::f64::consts::PI * progress).cos()));
            adam.step(self.net.params_mut(), &grad);
        }
        if !self.net.params().iter().all(|v| v.is_finite()) {
            return Err(CoreError::NonFinite { field: "mlp model parameters" });
        }
        self.adam = Some(adam);
        Ok(MlpModel { net: self.net.clone(), ..model })
    }
}

/// Per-component mean and standard deviation (floored, so constant inputs stay finite).
fn moments(rows: impl Iterator<Item = Vec<f64>> + Clone, d: usize) -> (Vec<f64>, Vec<f64>) {
    let count = rows.clone().count().max(1) as f64;
    let mut mean = vec![0.0; d];
    for r in rows.clone() {
        for (a, v) in mean.iter_mut().zip(&r) {
            *a += v / count;
        }
    }
    let mut var = vec![0.0; d];
    for r in rows {
        for ((a, v), mu) in var.iter_mut().zip(&r).zip(&mean) {
            *a += (v - mu).powi(2) / count;
        }
    }
    let scale = var.iter().map(|v| v.sqrt().max(1e-6)).collect();
    (mean, scale)
}
