//! Fitting an affine model to the buffer: Algorithm 2 (minibatch Adam) or ridge least squares.

use nalgebra::{DMatrix, DVector};
use rand::Rng;

use super::{AffineModel, FlowFit, FlowFitReport, ReplayBuffer, Transition};
use crate::error::{CoreError, Result};
use crate::optim::Adam;

/// How the regression is solved.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum FitMethod {
    /// Algorithm 2: `steps` Adam steps on minibatches of `batch` samples per fit, warm-started.
    Adam {
        /// Gradient steps per fit.
        steps: usize,
        /// Minibatch size M.
        batch: usize,
        /// Adam learning rate α (decayed ×0.01 cosine-wise over the steps of one fit).
        lr: f64,
    },
    /// Closed-form ridge regression with penalty `lambda` (the bias is not penalised).
    Ridge {
        /// The ridge penalty.
        lambda: f64,
    },
    /// Ridge regression whose penalty is chosen per fit by generalised cross-validation over
    /// a log grid (relative to the features' scale, 1e-12 … 1).
    RidgeGcv,
}

impl Default for FitMethod {
    fn default() -> Self {
        FitMethod::Adam { steps: 500, batch: 256, lr: 0.01 }
    }
}

/// Where the fit is pulled when the data do not determine it (directions the data never excited).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Prior {
    /// W0 = 0: for ẋ = f(x, u), "no dynamics".
    Zero,
    /// W0 = [I, 0, 0]: for x_{k+1} = F x_k + G u_k, "the state persists". Shrinking a one-step
    /// model towards zero instead would claim unexcited states vanish in one step.
    Identity,
}

/// The regression's resumable state.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RegressionState {
    /// W, column-major.
    pub weights: Vec<f64>,
    /// Adam's moments (Adam fits only).
    pub adam: Option<Adam>,
}

/// Regresses a target (ẋ, or x_{k+1}) on features z = (x, u, 1); keeps its weights between fits.
///
/// Ridge minimises ‖Y − WZ‖² + λ‖W − W0‖²; Adam starts from W0.
#[derive(Debug, Clone)]
pub struct LinearRegression {
    method: FitMethod,
    prior: Prior,
    n: usize,
    m: usize,
    bias: bool,
    /// Weights W (n × (n + m + 1)), column-major.
    weights: DMatrix<f64>,
    adam: Option<Adam>,
    /// The penalty the last ridge fit used (relative to the features' scale).
    chosen: Option<f64>,
}

/// The relative penalties GCV chooses from: 10^(−12 … 0) in quarter decades.
fn gcv_grid() -> impl Iterator<Item = f64> {
    (0..=48).map(|k| 10f64.powf(-12.0 + 0.25 * k as f64))
}

impl LinearRegression {
    /// A regression for states of dimension `n` and controls of dimension `m`, starting at W = 0.
    pub fn new(n: usize, m: usize, bias: bool, method: FitMethod, prior: Prior) -> Result<Self> {
        crate::error::nonzero("n", n)?;
        crate::error::nonzero("m", m)?;
        match method {
            FitMethod::Adam { steps, batch, lr } => {
                crate::error::nonzero("fit_steps", steps)?;
                crate::error::nonzero("fit_batch", batch)?;
                crate::error::positive("fit_lr", lr)?;
            }
            FitMethod::Ridge { lambda } => {
                if !(lambda >= 0.0 && lambda.is_finite()) {
                    return Err(CoreError::InvalidParameter {
                        field: "ridge_lambda",
                        value: lambda,
                        reason: "must be >= 0",
                    });
                }
            }
            FitMethod::RidgeGcv => {}
        }
        let mut weights = DMatrix::zeros(n, n + m + 1);
        if prior == Prior::Identity {
            weights.view_mut((0, 0), (n, n)).fill_with_identity();
        }
        Ok(Self { method, prior, n, m, bias, weights, adam: None, chosen: None })
    }

    /// The penalty of the last ridge fit, relative to the features' scale (GCV's choice, or the
    /// fixed one); `None` before a fit or for Adam.
    pub fn chosen_lambda(&self) -> Option<f64> {
        self.chosen
    }

    /// Fits on every transition in `buffer`, with `target` picking ẋ or x_{k+1}.
    pub fn fit<R: Rng>(
        &mut self,
        buffer: &ReplayBuffer,
        target: fn(&Transition) -> &[f64],
        rng: &mut R,
    ) -> Result<AffineModel> {
        self.fit_items(buffer.items(), target, rng)
    }

    /// Fits on `items` (a selection of the buffer).
    pub fn fit_items<R: Rng>(
        &mut self,
        items: &[Transition],
        target: fn(&Transition) -> &[f64],
        rng: &mut R,
    ) -> Result<AffineModel> {
        if items.is_empty() {
            return Err(CoreError::NotEnoughData { reason: "no transitions to fit".into() });
        }
        match self.method {
            FitMethod::Ridge { lambda } => self.fit_ridge(items, target, Some(lambda))?,
            FitMethod::RidgeGcv => self.fit_ridge(items, target, None)?,
            FitMethod::Adam { steps, batch, lr } => self.fit_adam(items, target, steps, batch, lr, rng),
        }
        Ok(self.model())
    }

    /// What a checkpoint must keep: the weights (Adam warm-starts from them) and Adam's moments.
    pub fn state(&self) -> RegressionState {
        RegressionState { weights: self.weights.as_slice().to_vec(), adam: self.adam.clone() }
    }

    /// Restores [`LinearRegression::state`].
    pub fn set_state(&mut self, state: RegressionState) -> Result<()> {
        if state.weights.len() != self.weights.len() {
            return Err(CoreError::InvalidDimension {
                field: "regression weights",
                reason: format!("expected {} entries, got {}", self.weights.len(), state.weights.len()),
            });
        }
        self.weights.as_mut_slice().copy_from_slice(&state.weights);
        self.adam = state.adam;
        Ok(())
    }

    /// The current model.
    pub fn model(&self) -> AffineModel {
        let (n, m) = (self.n, self.m);
        AffineModel::with_bias(
            self.weights.columns(0, n).into_owned(),
            self.weights.columns(n, m).into_owned(),
            if self.bias { self.weights.column(n + m).into_owned() } else { DVector::zeros(n) },
        )
    }

    /// Refines the current weights (a model of ẋ) by matching its exact flow over the observed
    /// intervals to the next states ([`FlowFit`]), from the start [`FlowFit::choose_start`]
    /// picks between them and `warm` (the last refined model). Under GCV the penalty is chosen
    /// again, on the trajectory problem's own linearisation near its optimum (a coarse fit at
    /// the finite-difference labels' penalty first): that choice reflects the labels' O(h)
    /// bias, not the data, and reused it leaves the model regularised and wrong.
    pub fn refine_by_flow(
        &mut self,
        items: &[Transition],
        fit: &FlowFit,
        warm: &RegressionState,
    ) -> Result<FlowFitReport> {
        let warm = DMatrix::from_column_slice(self.n, self.n + self.m + 1, &warm.weights);
        fit.choose_start(&mut self.weights, &warm, items, self.bias);
        let mut relative = self.chosen.unwrap_or(1e-12);
        let mut coarse = None;
        if self.method == FitMethod::RidgeGcv {
            let rough = FlowFit { max_iterations: fit.max_iterations.min(10), tolerance: 1e-4 };
            coarse = Some(rough.refine(&mut self.weights, items, self.bias, relative)?);
            let (z, y) = fit.linearised_regression(&self.weights, items, self.bias);
            let gram = &z * z.transpose();
            let scale = (0..self.n + self.m).map(|i| gram[(i, i)]).sum::<f64>() / (self.n + self.m) as f64;
            relative = self.gcv(&z, &y, &gram, scale.max(f64::MIN_POSITIVE))?;
            self.chosen = Some(relative);
        }
        let report = fit.refine(&mut self.weights, items, self.bias, relative)?;
        Ok(match coarse {
            None => report,
            Some(c) => FlowFitReport {
                iterations: c.iterations + report.iterations,
                rejected: c.rejected + report.rejected,
                initial_rss: c.initial_rss,
                ..report
            },
        })
    }

    fn features_into(&self, tr: &Transition, z: &mut [f64]) {
        let (n, m) = (self.n, self.m);
        z[..n].copy_from_slice(&tr.x);
        z[n..n + m].copy_from_slice(&tr.u);
        z[n + m] = if self.bias { 1.0 } else { 0.0 };
    }

    /// Ridge with the relative penalty `lambda`, or GCV's choice when `None`.
    fn fit_ridge(
        &mut self,
        items: &[Transition],
        target: fn(&Transition) -> &[f64],
        lambda: Option<f64>,
    ) -> Result<()> {
        let d = self.n + self.m + 1;
        let mut z = DMatrix::zeros(d, items.len());
        let mut y = DMatrix::zeros(self.n, items.len());
        for (j, tr) in items.iter().enumerate() {
            self.features_into(tr, z.column_mut(j).as_mut_slice());
            y.column_mut(j).copy_from_slice(target(tr));
        }
        let mut gram = &z * z.transpose();
        // The penalty is relative to the features' scale, so it stays meaningful (and the
        // Gram matrix invertible) whatever the magnitude of the data.
        let scale = (0..self.n + self.m).map(|i| gram[(i, i)]).sum::<f64>() / (self.n + self.m) as f64;
        if !gram.iter().all(|v| v.is_finite()) {
            return Err(CoreError::NonFinite { field: "ridge regression data (the rollouts diverged)" });
        }
        let lambda = match lambda {
            Some(l) => l,
            None => self.gcv(&z, &y, &gram, scale.max(1.0))?,
        };
        self.chosen = Some(lambda);
        let penalty = lambda.max(1e-12) * scale.max(1.0);
        for i in 0..self.n + self.m {
            gram[(i, i)] += penalty;
        }
        gram[(d - 1, d - 1)] = if self.bias { gram[(d - 1, d - 1)] + penalty } else { 1.0 };
        let mut rhs = &z * y.transpose();
        if self.prior == Prior::Identity {
            // + λ W0ᵀ with W0 = [I, 0, 0]
            for i in 0..self.n {
                rhs[(i, i)] += penalty;
            }
        }
        if !gram.iter().chain(rhs.iter()).all(|v| v.is_finite()) {
            return Err(CoreError::NonFinite { field: "ridge regression data (the rollouts diverged)" });
        }
        let solution = match gram.clone().cholesky() {
            Some(chol) => chol.solve(&rhs),
            None => gram
                .try_svd(true, true, f64::EPSILON, 10_000)
                .ok_or(CoreError::Singular { what: "ridge regression Gram matrix" })?
                .solve(&rhs, 1e-12 * scale.max(1.0))
                .map_err(|_| CoreError::Singular { what: "ridge regression Gram matrix" })?,
        };
        if !solution.iter().all(|v| v.is_finite()) {
            return Err(CoreError::NonFinite { field: "ridge regression weights" });
        }
        self.weights = solution.transpose();
        Ok(())
    }

    /// The relative penalty minimising GCV(λ) = N·RSS(λ) / (N − df(λ))², from one symmetric
    /// eigendecomposition of the Gram matrix G = ZZᵀ = V diag(s) Vᵀ (with the prior W0 taken out
    /// of the targets: Y' = Y − W0 Z). With P̃ = Y'ZᵀV, df = Σ s/(s+λ) and
    /// RSS = ‖Y'‖² − Σ_i ‖P̃_i‖² (2/(s_i+λ) − s_i/(s_i+λ)²). The penalty here falls on every
    /// feature alike (the bias too); the final solve then uses the chosen value.
    fn gcv(&self, z: &DMatrix<f64>, y: &DMatrix<f64>, gram: &DMatrix<f64>, scale: f64) -> Result<f64> {
        let (n, samples) = (self.n, z.ncols() as f64);
        // Without a bias the constant feature is all zeros: leave it out.
        let d = if self.bias { gram.nrows() } else { gram.nrows() - 1 };
        let g = gram.view((0, 0), (d, d)).into_owned();
        let mut y_prime = y.clone();
        if self.prior == Prior::Identity {
            y_prime -= z.rows(0, n);
        }
        let p = &y_prime * z.rows(0, d).transpose();
        let eig = nalgebra::SymmetricEigen::try_new(g, f64::EPSILON, 10_000)
            .ok_or(CoreError::Singular { what: "ridge regression Gram matrix (GCV)" })?;
        let projected = p * &eig.eigenvectors;
        let weights: Vec<f64> = projected.column_iter().map(|c| c.norm_squared()).collect();
        let total = y_prime.norm_squared();
        let mut best = (f64::INFINITY, 1e-6);
        for rel in gcv_grid() {
            let lambda = rel * scale;
            let (mut df, mut explained) = (0.0, 0.0);
            for (s, w) in eig.eigenvalues.iter().zip(&weights) {
                let s = s.max(0.0);
                df += s / (s + lambda);
                explained += w * (2.0 / (s + lambda) - s / (s + lambda).powi(2));
            }
            let rss = (total - explained).max(0.0);
            let denominator = (samples - df).max(1e-9);
            let score = samples * rss / (denominator * denominator);
            if score < best.0 {
                best = (score, rel);
            }
        }
        Ok(best.1)
    }

    fn fit_adam<R: Rng>(
        &mut self,
        items: &[Transition],
        target: fn(&Transition) -> &[f64],
        steps: usize,
        batch: usize,
        lr: f64,
        rng: &mut R,
    ) {
        let (n, d) = (self.n, self.n + self.m + 1);
        let mut adam = self.adam.take().unwrap_or_else(|| Adam::new(n * d, lr));
        let mut z = DMatrix::zeros(d, batch);
        let mut y = DMatrix::zeros(n, batch);
        let mut residual = DMatrix::zeros(n, batch);
        let mut grad = DMatrix::zeros(n, d);
        for step in 0..steps {
            for j in 0..batch {
                let tr = &items[rng.random_range(0..items.len())];
                self.features_into(tr, z.column_mut(j).as_mut_slice());
                y.column_mut(j).copy_from_slice(target(tr));
            }
            // residual = W z − y; ∇ = (2/M) residual zᵀ
            residual.copy_from(&y);
            residual.gemm(1.0, &self.weights, &z, -1.0);
            grad.fill(0.0);
            for j in 0..batch {
                grad.ger(2.0 / batch as f64, &residual.column(j), &z.column(j), 1.0);
            }
            let progress = step as f64 / steps as f64;
            adam.lr = lr * (0.01 + 0.99 * 0.5 * (1.0 + (std::f64::consts::PI * progress).cos()));
            adam.step(self.weights.as_mut_slice(), grad.as_slice());
        }
        self.adam = Some(adam);
    }
}
