//! A one-hidden-layer tanh network u = W2 tanh(W1 x + b1) + b2, optionally with time as an
//! input: u = W2 tanh(W1 x + w_t·t/T + b1) + b2 (a finite-horizon optimum is time-varying), and
//! optionally bounded: u = u_max ⊙ tanh(W2 tanh(…) + b2), inside the plant's torque limits
//! everywhere, with a gradient (a clipped command has none), and optionally reading angles as
//! (sin θ, cos θ) ([`AngleFeatures`]): W1 then multiplies φ(x).

use nalgebra::{DMatrixView, DMatrixViewMut};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use super::{add_row_sums, FusedStage, Policy, Pullback};
use crate::angles::AngleFeatures;
use crate::error::{nonzero, Result};
use crate::{activation, kernels};

/// Parameters: W1 (h×dim φ(x)), b1 (h), W2 (m×h), b2 (m), each column-major, in that order, then
/// w_t (h) when time is an input.
#[derive(Debug, Clone, PartialEq)]
pub struct MlpPolicy {
    n: usize,
    m: usize,
    hidden: usize,
    /// T, when t/T is an input.
    horizon: Option<f64>,
    /// The bound of a squashed output.
    u_max: Option<Vec<f64>>,
    /// The input map φ (identity unless some coordinates are angles).
    features: AngleFeatures,
    params: Vec<f64>,
}

impl MlpPolicy {
    /// W1 ~ N(0, 1/n), everything else zero, so the initial policy is u = 0 like K = 0.
    pub fn new(n: usize, m: usize, hidden: usize, seed: u64) -> Result<Self> {
        Self::build(n, m, hidden, None, AngleFeatures::default(), seed)
    }

    /// [`MlpPolicy::new`] reading the coordinates `periodic` marks as (sin θ, cos θ).
    pub fn on_angles(n: usize, m: usize, hidden: usize, periodic: &[bool], seed: u64) -> Result<Self> {
        Self::with_inputs(n, m, hidden, None, periodic, seed)
    }

    /// The general network: t/T an input when `horizon` is given, the coordinates `periodic`
    /// marks read as angles (empty: none).
    pub fn with_inputs(
        n: usize,
        m: usize,
        hidden: usize,
        horizon: Option<f64>,
        periodic: &[bool],
        seed: u64,
    ) -> Result<Self> {
        if !periodic.is_empty() && periodic.len() != n {
            return Err(crate::CoreError::InvalidDimension {
                field: "periodic",
                reason: format!("{} entries for a state of dimension {n}", periodic.len()),
            });
        }
        if let Some(horizon) = horizon {
            crate::error::positive("horizon", horizon)?;
        }
        Self::build(n, m, hidden, horizon, AngleFeatures::new(periodic), seed)
    }

    /// Which inputs it reads as angles (empty: none).
    pub fn periodic(&self) -> &[bool] {
        self.features.periodic()
    }

    /// [`MlpPolicy::new`] with t/T as an input (w_t starts at zero: the initial policy is the
    /// same as without it).
    pub fn with_time(n: usize, m: usize, hidden: usize, horizon: f64, seed: u64) -> Result<Self> {
        Self::with_inputs(n, m, hidden, Some(horizon), &[], seed)
    }

    /// T if time is an input.
    pub fn horizon(&self) -> Option<f64> {
        self.horizon
    }

    /// The same network with its output squashed into ±u_max (m entries > 0).
    pub fn bounded(mut self, u_max: Vec<f64>) -> Result<Self> {
        if u_max.len() != self.m || !u_max.iter().all(|u| *u > 0.0 && u.is_finite()) {
            return Err(crate::CoreError::InvalidDimension {
                field: "u_max",
                reason: format!("a bounded policy needs {} finite bounds > 0", self.m),
            });
        }
        self.u_max = Some(u_max);
        Ok(self)
    }

    /// The bound of its output, if squashed.
    pub fn u_max(&self) -> Option<&[f64]> {
        self.u_max.as_deref()
    }

    fn build(
        n: usize,
        m: usize,
        hidden: usize,
        horizon: Option<f64>,
        features: AngleFeatures,
        seed: u64,
    ) -> Result<Self> {
        nonzero("n", n)?;
        nonzero("m", m)?;
        nonzero("hidden", hidden)?;
        let inputs = features.dim(n);
        let len = hidden * inputs + hidden + m * hidden + m + if horizon.is_some() { hidden } else { 0 };
        let mut params = vec![0.0; len];
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let std = 1.0 / (inputs as f64).sqrt();
        for w in &mut params[..hidden * inputs] {
            let z: f64 = StandardNormal.sample(&mut rng);
            *w = std * z;
        }
        Ok(Self { n, m, hidden, horizon, u_max: None, features, params })
    }

    /// dim φ(x): the columns of W1.
    fn inputs(&self) -> usize {
        self.features.dim(self.n)
    }

    fn offsets(&self) -> (usize, usize, usize) {
        let w1 = self.hidden * self.inputs();
        let b1 = w1 + self.hidden;
        let w2 = b1 + self.m * self.hidden;
        (w1, b1, w2)
    }

    /// w_t (empty without a time input) and t/T.
    fn time_input(&self, t: f64) -> (&[f64], f64) {
        let end = self.offsets().2 + self.m;
        (&self.params[end..], self.horizon.map_or(0.0, |horizon| t / horizon))
    }

    /// H = tanh(W1 φ(X) + w_t·t/T + b1) into `h` (hidden×B); `phi` holds φ(X) unless φ is
    /// the identity.
    fn hidden_layer(&self, t: f64, x: &DMatrixView<f64>, h: &mut DMatrixViewMut<f64>, phi: &mut [f64]) {
        let (o1, o2, _) = self.offsets();
        let w1 = DMatrixView::from_slice(&self.params[..o1], self.hidden, self.inputs());
        let b1 = &self.params[o1..o2];
        let (wt, tau) = self.time_input(t);
        if self.features.is_identity() {
            kernels::gemm(1.0, &w1, x, 0.0, h);
        } else {
            let len = self.inputs() * x.ncols();
            self.features.embed(x, &mut DMatrixViewMut::from_slice(&mut phi[..len], self.inputs(), x.ncols()));
            let phi = DMatrixView::from_slice(&phi[..len], self.inputs(), x.ncols());
            kernels::gemm(1.0, &w1, &phi, 0.0, h);
        }
        match kernels::contiguous_mut(h) {
            Some((values, _, _)) => {
                for col in values.chunks_exact_mut(self.hidden) {
                    col.iter_mut().zip(b1).for_each(|(z, b)| *z += b);
                    col.iter_mut().zip(wt).for_each(|(z, w)| *z += w * tau);
                }
            }
            None => {
                for mut col in h.column_iter_mut() {
                    col.iter_mut().zip(b1).for_each(|(z, b)| *z += b);
                    col.iter_mut().zip(wt).for_each(|(z, w)| *z += w * tau);
                }
            }
        }
        activation::tanh_matrix(h);
    }

    /// The scratch of a batch: the network's layers, and the output layer's 2·m·B entries.
    fn split_scratch<'s>(&self, batch: usize, scratch: &'s mut [f64]) -> (Layers<'s>, &'s mut [f64]) {
        let hb = self.hidden * batch;
        let (h, rest) = scratch.split_at_mut(hb);
        let (z_bar, rest) = rest.split_at_mut(hb);
        let (out, phi) = rest.split_at_mut(2 * self.m * batch);
        let (phi, phi_bar) = phi.split_at_mut(phi.len() / 2);
        (Layers { h, z_bar, phi, phi_bar }, out)
    }

    /// The scratch of a batch with H and φ(X) of `x` computed into it.
    fn hidden_pass<'s>(&self, t: f64, x: &DMatrixView<f64>, scratch: &'s mut [f64]) -> (Layers<'s>, &'s mut [f64]) {
        let batch = x.ncols();
        let (layers, out) = self.split_scratch(batch, scratch);
        let mut h = DMatrixViewMut::from_slice(&mut *layers.h, self.hidden, batch);
        self.hidden_layer(t, x, &mut h, &mut *layers.phi);
        (layers, out)
    }

    /// U = W2 H + b2.
    fn output_layer(&self, h: &DMatrixView<f64>, u: &mut DMatrixViewMut<f64>) {
        let (_, o2, o3) = self.offsets();
        let w2 = DMatrixView::from_slice(&self.params[o2..o3], self.m, self.hidden);
        kernels::gemm(1.0, &w2, h, 0.0, u);
        let b2 = &self.params[o3..o3 + self.m];
        for col in u.column_iter_mut() {
            col.into_iter().zip(b2).for_each(|(c, b)| *c += b);
        }
    }

    /// The squashed output layer: 1 − tanh²(W2 H + b2) into the first m·B entries of `out`,
    /// and u_max ⊙ tanh(W2 H + b2) into `u` when given.
    fn squash(&self, layers: &Layers<'_>, batch: usize, out: &mut [f64], mut u: Option<&mut DMatrixViewMut<f64>>) {
        let (m, (_, o2, o3)) = (self.m, self.offsets());
        let u_max = self.u_max.as_deref().unwrap_or_default();
        let (slope, _) = out.split_at_mut(m * batch);
        let mut v = DMatrixViewMut::from_slice(slope, m, batch);
        let w2 = DMatrixView::from_slice(&self.params[o2..o3], m, self.hidden);
        kernels::gemm(1.0, &w2, &DMatrixView::from_slice(layers.h, self.hidden, batch), 0.0, &mut v);
        let b2 = &self.params[o3..o3 + m];
        for j in 0..batch {
            for i in 0..m {
                let s = activation::tanh(v[(i, j)] + b2[i]);
                v[(i, j)] = 1.0 - s * s;
                if let Some(u) = u.as_deref_mut() {
                    u[(i, j)] = u_max[i] * s;
                }
            }
        }
    }

    /// The cotangent of v = W2 H + b2 from Ū: Ū ⊙ u_max ⊙ (1 − tanh² v), into the second half
    /// of `out` (its first half holds the slopes [`MlpPolicy::squash`] wrote).
    fn squashed_cotangent<'o>(&self, u_bar: &DMatrixView<f64>, out: &'o mut [f64]) -> DMatrixView<'o, f64> {
        let u_max = self.u_max.as_deref().unwrap_or_default();
        let (m, batch) = u_bar.shape();
        let (slope, v_bar) = out.split_at_mut(m * batch);
        for (k, (vb, d)) in v_bar.iter_mut().zip(slope.iter()).enumerate() {
            *vb = u_bar[k] * u_max[k % m] * d;
        }
        DMatrixView::from_slice(&out[m * batch..2 * m * batch], m, batch)
    }

    /// Given V̄ = ∂L/∂(W2 H + b2), adds the parameters' cotangent to `p_bar` and the states' to
    /// `x_bar`; `layers` holds H and φ(X) of the same X.
    fn backward(
        &self,
        t: f64,
        x: &DMatrixView<f64>,
        layers: &mut Layers<'_>,
        v_bar: &DMatrixView<f64>,
        mut x_bar: DMatrixViewMut<f64>,
        p_bar: &mut [f64],
    ) {
        let batch = x.ncols();
        let (hd, m) = (self.hidden, self.m);
        let (o1, o2, o3) = self.offsets();
        let inputs = self.inputs();
        let h = DMatrixView::from_slice(layers.h, hd, batch);
        let (w1_bar, rest) = p_bar.split_at_mut(o1);
        let (b1_bar, rest) = rest.split_at_mut(o2 - o1);
        let (w2_bar, rest) = rest.split_at_mut(o3 - o2);
        let (b2_bar, wt_bar) = rest.split_at_mut(m);
        // Output layer: W̄2 += V̄ Hᵀ, b̄2 += Σ V̄.
        let mut w2_bar = DMatrixViewMut::from_slice(w2_bar, m, hd);
        kernels::gemm_nt(1.0, v_bar, &h, 1.0, &mut w2_bar);
        add_row_sums(v_bar, b2_bar);
        // Z̄ = (W2ᵀV̄) ⊙ (1 − H²), on the slices: the views' iterators do not vectorise.
        let w2 = DMatrixView::from_slice(&self.params[o2..o3], m, hd);
        kernels::gemm_tn(1.0, &w2, v_bar, 0.0, &mut DMatrixViewMut::from_slice(layers.z_bar, hd, batch));
        layers.z_bar.iter_mut().zip(layers.h.iter()).for_each(|(zb, hv)| *zb *= 1.0 - hv * hv);
        let z_bar = DMatrixView::from_slice(layers.z_bar, hd, batch);
        let mut w1_bar = DMatrixViewMut::from_slice(w1_bar, hd, inputs);
        if self.features.is_identity() {
            kernels::gemm_nt(1.0, &z_bar, x, 1.0, &mut w1_bar);
        } else {
            let phi = DMatrixView::from_slice(&layers.phi[..inputs * batch], inputs, batch);
            kernels::gemm_nt(1.0, &z_bar, &phi, 1.0, &mut w1_bar);
        }
        add_row_sums(&z_bar, b1_bar);
        if !wt_bar.is_empty() {
            let tau = self.time_input(t).1;
            for (i, w) in wt_bar.iter_mut().enumerate() {
                *w += tau * z_bar.row(i).sum();
            }
        }
        let w1 = DMatrixView::from_slice(&self.params[..o1], hd, inputs);
        if self.features.is_identity() {
            kernels::gemm_tn(1.0, &w1, &z_bar, 1.0, &mut x_bar);
        } else {
            let mut phi_bar = DMatrixViewMut::from_slice(&mut layers.phi_bar[..inputs * batch], inputs, batch);
            kernels::gemm_tn(1.0, &w1, &z_bar, 0.0, &mut phi_bar);
            self.features.pullback(x, &phi_bar.as_view(), &mut x_bar);
        }
    }
}

/// A batch's scratch for the network: H (hidden×B), Z̄ (hidden×B), φ(X) and φ̄ (dim φ × B).
struct Layers<'s> {
    h: &'s mut [f64],
    z_bar: &'s mut [f64],
    phi: &'s mut [f64],
    phi_bar: &'s mut [f64],
}

impl Policy for MlpPolicy {
    fn n_inputs(&self) -> usize {
        self.n
    }

    fn n_outputs(&self) -> usize {
        self.m
    }

    fn params(&self) -> &[f64] {
        &self.params
    }

    fn params_mut(&mut self) -> &mut [f64] {
        &mut self.params
    }

    fn scratch_len(&self, batch: usize) -> usize {
        let phi = if self.features.is_identity() { 0 } else { 2 * self.inputs() * batch };
        2 * self.hidden * batch + 2 * self.m * batch + phi
    }

    fn forward(&self, t: f64, x: DMatrixView<f64>, mut u: DMatrixViewMut<f64>, scratch: &mut [f64]) {
        let (layers, _) = self.hidden_pass(t, &x, scratch);
        self.output_layer(&DMatrixView::from_slice(layers.h, self.hidden, x.ncols()), &mut u);
        if let Some(u_max) = &self.u_max {
            for col in u.column_iter_mut() {
                for (c, bound) in col.into_iter().zip(u_max) {
                    *c = bound * activation::tanh(*c);
                }
            }
        }
    }

    fn vjp(
        &self,
        t: f64,
        x: DMatrixView<f64>,
        u_bar: DMatrixView<f64>,
        x_bar: DMatrixViewMut<f64>,
        p_bar: &mut [f64],
        scratch: &mut [f64],
    ) {
        let (mut layers, out) = self.hidden_pass(t, &x, scratch);
        if self.u_max.is_none() {
            return self.backward(t, &x, &mut layers, &u_bar, x_bar, p_bar);
        }
        self.squash(&layers, x.ncols(), out, None);
        let v_bar = self.squashed_cotangent(&u_bar, out);
        self.backward(t, &x, &mut layers, &v_bar, x_bar, p_bar);
    }

    fn forward_vjp(
        &self,
        t: f64,
        x: DMatrixView<f64>,
        stage: FusedStage<'_>,
        pullback: &mut Pullback<'_>,
        scratch: &mut [f64],
    ) {
        let FusedStage { mut u, mut u_bar, mut x_bar, p_bar } = stage;
        // The hidden layer once for both passes: `vjp` alone has to recompute it.
        let batch = x.ncols();
        let (mut layers, out) = self.hidden_pass(t, &x, scratch);
        if self.u_max.is_none() {
            self.output_layer(&DMatrixView::from_slice(layers.h, self.hidden, batch), &mut u);
            pullback(u.as_view(), u_bar.as_view_mut(), x_bar.as_view_mut());
            return self.backward(t, &x, &mut layers, &u_bar.as_view(), x_bar, p_bar);
        }
        self.squash(&layers, batch, out, Some(&mut u));
        pullback(u.as_view(), u_bar.as_view_mut(), x_bar.as_view_mut());
        let v_bar = self.squashed_cotangent(&u_bar.as_view(), out);
        self.backward(t, &x, &mut layers, &v_bar, x_bar, p_bar);
    }

    fn clone_box(&self) -> Box<dyn Policy> {
        Box::new(self.clone())
    }

    fn as_mlp(&self) -> Option<&MlpPolicy> {
        Some(self)
    }
}
