//! The continuous-discrete extended Kalman filter: the mean follows the model's ODE over each
//! actual interval between capture times (with the commands that held in it), the covariance
//! its linearisation at the interval's start, discretised exactly (Van Loan); each measurement
//! updates at its capture time, and the estimate is predicted forward to the actuation time.
//!
//! An EKF rather than a UKF or a moving-horizon estimator: the models here are smooth and
//! their Jacobians exact through the VJP (one per interval), the intervals short (10–100 ms),
//! so the linearisation error is far below the sensor noise, and one update costs a matrix
//! exponential of 2n × 2n, not 2n + 1 solves (UKF) or an optimisation (MHE).
//!
//! It never diverges silently: a NaN measurement is skipped, an absurd innovation (beyond the
//! gate) rejected, a run of rejections resets the filter to the measurement, the variances are
//! bounded, and each is counted in [`FilterStats`].

use nalgebra::{DMatrix, DVector};

use super::config::FilterConfig;
use super::discretise::van_loan;
use super::held::HeldModel;
use super::Sensor;
use crate::error::{CoreError, Result};
use crate::model::{jacobians, Dynamics};
use crate::ode::{integrate, NoObserver, SolveOptions, Tolerances};

/// The filter's belief about the state at time `t`: mean and covariance.
#[derive(Debug, Clone, PartialEq)]
pub struct Belief {
    /// The time the belief is about (the last capture time).
    pub t: f64,
    /// The mean x̂.
    pub x: DVector<f64>,
    /// The covariance P.
    pub p: DMatrix<f64>,
}

impl Belief {
    /// σ of each coordinate (√diag P).
    pub fn std(&self) -> Vec<f64> {
        self.p.diagonal().iter().map(|v| v.max(0.0).sqrt()).collect()
    }
}

/// What one measurement did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// The first measurement: the filter started from it.
    Initialised,
    /// A Kalman update.
    Updated,
    /// Beyond the gate: ignored (the belief was only predicted).
    Rejected,
    /// The last `resets_after` were rejected, or the belief was not finite: restarted from it.
    Reset,
    /// Not finite, or captured before the belief's time: ignored.
    Skipped,
}

/// How many measurements met each fate.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct FilterStats {
    /// Kalman updates.
    pub updates: u64,
    /// Measurements beyond the gate.
    pub rejected: u64,
    /// Restarts from a measurement (after rejections, or a non-finite belief).
    pub resets: u64,
    /// Non-finite measurements, and measurements older than the belief.
    pub skipped: u64,
}

/// A continuous-discrete EKF for one sensor.
#[derive(Debug, Clone)]
pub struct Ekf {
    sensor: Sensor,
    config: FilterConfig,
    qc: DMatrix<f64>,
    h: DMatrix<f64>,
    r: DMatrix<f64>,
    m: usize,
    belief: Option<Belief>,
    /// The commands applied, each from its time on, in order; pruned to the one in effect at
    /// the belief's time.
    commands: Vec<(f64, Vec<f64>)>,
    rejected_in_row: usize,
    stats: FilterStats,
    /// The last measurement's prediction step, for a smoother.
    last_step: Option<PredictionStep>,
}

/// One prediction between measurements: the prior it reached and the transition Φ it used
/// (what the Rauch–Tung–Striebel smoother runs backwards).
#[derive(Debug, Clone, PartialEq)]
pub struct PredictionStep {
    /// The belief predicted to the measurement's time, before its update.
    pub prior: Belief,
    /// The linearised transition over the interval (the product over its pieces).
    pub phi: DMatrix<f64>,
}

impl Ekf {
    /// A filter for `sensor` on a plant with m controls.
    pub fn new(sensor: Sensor, config: FilterConfig, m: usize) -> Result<Self> {
        config.validate(sensor.n())?;
        let qc = DMatrix::from_diagonal(&DVector::from_column_slice(&config.process_noise));
        let (h, r) = (sensor.h(), sensor.r());
        Ok(Self {
            sensor,
            config,
            qc,
            h,
            r,
            m,
            belief: None,
            commands: Vec::new(),
            rejected_in_row: 0,
            stats: FilterStats::default(),
            last_step: None,
        })
    }

    /// The current belief (none before the first measurement).
    pub fn belief(&self) -> Option<&Belief> {
        self.belief.as_ref()
    }

    /// The counts so far.
    pub fn stats(&self) -> FilterStats {
        self.stats
    }

    /// The prediction step of the last measurement that updated or was rejected (none for
    /// one that initialised, reset or was skipped).
    pub fn last_step(&self) -> Option<&PredictionStep> {
        self.last_step.as_ref()
    }

    /// The sensor it filters.
    pub fn sensor(&self) -> &Sensor {
        &self.sensor
    }

    /// Forgets the belief and the commands (a new episode); the counts stay.
    pub fn restart(&mut self) {
        self.belief = None;
        self.commands.clear();
        self.rejected_in_row = 0;
    }

    /// Records that `u` is applied from time `t` on.
    pub fn command(&mut self, t: f64, u: &[f64]) {
        // A command that replaces later ones (a clock that went back) drops them.
        self.commands.retain(|(s, _)| *s < t);
        self.commands.push((t, u.to_vec()));
    }

    /// Takes measurement `y` captured at `t`, predicting the belief to `t` under `model` first.
    pub fn measure(&mut self, model: &dyn Dynamics, t: f64, y: &[f64]) -> Result<Outcome> {
        if y.len() != self.sensor.dim() {
            return Err(CoreError::InvalidDimension {
                field: "y",
                reason: format!("{} values for a sensor of dimension {}", y.len(), self.sensor.dim()),
            });
        }
        self.last_step = None;
        if !t.is_finite() || y.iter().any(|v| !v.is_finite()) {
            self.stats.skipped += 1;
            return Ok(Outcome::Skipped);
        }
        let Some(mut belief) = self.belief.take() else {
            self.belief = Some(self.initial(t, y));
            return Ok(Outcome::Initialised);
        };
        if t < belief.t {
            self.belief = Some(belief);
            self.stats.skipped += 1;
            return Ok(Outcome::Skipped);
        }
        let predicted = self.propagate(model, &mut belief, t, true);
        let outcome = match predicted {
            Ok(phi) => {
                let prior = belief.clone();
                let outcome = self.update(&mut belief, y);
                self.last_step = Some(PredictionStep { prior, phi });
                outcome
            }
            Err(_) => Outcome::Reset,
        };
        let finite = belief.x.iter().chain(belief.p.iter()).all(|v| v.is_finite());
        let outcome = if outcome == Outcome::Reset || !finite { self.reset(t, y) } else { outcome };
        if outcome == Outcome::Reset {
            self.last_step = None;
        } else {
            self.bound(&mut belief.p);
            self.belief = Some(belief);
        }
        self.prune();
        Ok(outcome)
    }

    /// The mean predicted to time `t` (≥ the belief's time) under `model` and the commands.
    pub fn predict_to(&self, model: &dyn Dynamics, t: f64) -> Result<Option<DVector<f64>>> {
        let Some(belief) = &self.belief else { return Ok(None) };
        let mut ahead = Belief { t: belief.t, x: belief.x.clone(), p: DMatrix::zeros(0, 0) };
        self.propagate(model, &mut ahead, t, false)?;
        Ok(Some(ahead.x))
    }

    /// The belief at the first measurement: measured coordinates from y with the sensor's
    /// variance, the others at the configured mean and spread.
    fn initial(&self, t: f64, y: &[f64]) -> Belief {
        let mut x = DVector::from_column_slice(&self.config.initial_mean);
        let mut p =
            DMatrix::from_diagonal(&DVector::from_iterator(x.len(), self.config.initial_std.iter().map(|s| s * s)));
        for (j, i) in self.sensor.measured().iter().enumerate() {
            x[*i] = y[j];
            p[(*i, *i)] = self.r[(j, j)].max(self.config.min_variance);
        }
        Belief { t, x, p }
    }

    fn reset(&mut self, t: f64, y: &[f64]) -> Outcome {
        self.stats.resets += 1;
        self.rejected_in_row = 0;
        self.belief = Some(self.initial(t, y));
        Outcome::Reset
    }

    /// The Kalman update in Joseph form, behind the innovation gate.
    fn update(&mut self, belief: &mut Belief, y: &[f64]) -> Outcome {
        let mut nu = DVector::from_column_slice(y) - &self.h * &belief.x;
        for (j, periodic) in self.sensor.periodic().iter().enumerate() {
            if *periodic {
                let pi = std::f64::consts::PI;
                nu[j] = (nu[j] + pi).rem_euclid(2.0 * pi) - pi;
            }
        }
        let ph_t = &belief.p * self.h.transpose();
        let mut s = &self.h * &ph_t + &self.r;
        for j in 0..s.nrows() {
            s[(j, j)] = s[(j, j)].max(self.config.min_variance);
        }
        let Some(chol) = s.cholesky() else { return Outcome::Reset };
        let distance = nu.dot(&chol.solve(&nu));
        let k = self.sensor.dim() as f64;
        if !(distance <= self.config.gate * self.config.gate * k) {
            self.stats.rejected += 1;
            self.rejected_in_row += 1;
            return if self.rejected_in_row >= self.config.resets_after { Outcome::Reset } else { Outcome::Rejected };
        }
        // K = P Hᵀ S⁻¹.
        let gain = chol.solve(&ph_t.transpose()).transpose();
        belief.x += &gain * nu;
        let i_kh = DMatrix::identity(belief.p.nrows(), belief.p.nrows()) - &gain * &self.h;
        belief.p = &i_kh * &belief.p * i_kh.transpose() + &gain * &self.r * gain.transpose();
        self.rejected_in_row = 0;
        self.stats.updates += 1;
        Outcome::Updated
    }

    /// Moves `belief` to time `to` through the model under the commands in effect, piece by
    /// piece; the covariance too when `covariance`. Returns the transition Φ over the whole
    /// interval (the identity without `covariance`).
    fn propagate(&self, model: &dyn Dynamics, belief: &mut Belief, to: f64, covariance: bool) -> Result<DMatrix<f64>> {
        let n = belief.x.len();
        let mut total = DMatrix::identity(n, n);
        let opts = SolveOptions::dopri5_at(Tolerances::LEARNING);
        let mut held = HeldModel::new(model);
        let mut cuts: Vec<f64> = self.commands.iter().map(|(s, _)| *s).filter(|s| *s > belief.t && *s < to).collect();
        cuts.push(to);
        let zero = vec![0.0; self.m];
        for cut in cuts {
            let dt = cut - belief.t;
            if dt <= 0.0 {
                continue;
            }
            let u = self.commands.iter().rev().find(|(s, _)| *s <= belief.t).map_or(&zero, |(_, u)| u);
            if covariance {
                let (a, _) = jacobians(model, belief.x.as_slice(), u);
                let (phi, qd) = van_loan(&a, &self.qc, dt);
                belief.p = &phi * &belief.p * phi.transpose() + qd;
                total = &phi * total;
            }
            held.hold(u);
            integrate(&mut held, &opts, belief.t, cut, belief.x.as_mut_slice(), &mut NoObserver)?;
            belief.t = cut;
        }
        Ok(total)
    }

    /// Bounds every variance of P (scaling its row and column, so P stays positive
    /// semi-definite) and keeps it symmetric.
    fn bound(&self, p: &mut DMatrix<f64>) {
        let max = self.config.max_variance;
        for i in 0..p.nrows() {
            if p[(i, i)] > max {
                let scale = (max / p[(i, i)]).sqrt();
                p.row_mut(i).scale_mut(scale);
                p.column_mut(i).scale_mut(scale);
            }
        }
        let symmetric = (&*p + p.transpose()) * 0.5;
        *p = symmetric;
    }

    /// Drops the commands that ended before the belief's time.
    fn prune(&mut self) {
        let Some(belief) = &self.belief else { return };
        let in_effect = self.commands.iter().rposition(|(s, _)| *s <= belief.t);
        if let Some(k) = in_effect {
            self.commands.drain(..k);
        }
    }
}
