//! Dense output: the forward trajectory kept per accepted step and interpolated anywhere.

use super::tableau::DOPRI5_DENSE;
use super::StepObserver;

/// The continuous solution of a Dopri5 solve: five coefficient vectors per accepted step.
///
/// This is the adjoint's checkpoint store: its size grows with the number of *accepted
/// steps* the adaptive solver chose, never with a control interval dt.
#[derive(Debug, Default, Clone)]
pub struct DenseTrajectory {
    dim: usize,
    t0: Vec<f64>,
    h: Vec<f64>,
    coeffs: Vec<f64>,
    unsupported: bool,
}

impl DenseTrajectory {
    /// An empty trajectory for states of length `dim`.
    pub fn new(dim: usize) -> Self {
        Self { dim, ..Self::default() }
    }

    /// Forgets all steps, keeping the allocation, for a state of length `dim`.
    pub fn reset(&mut self, dim: usize) {
        self.dim = dim;
        self.t0.clear();
        self.h.clear();
        self.coeffs.clear();
        self.unsupported = false;
    }

    /// Number of recorded steps.
    pub fn steps(&self) -> usize {
        self.t0.len()
    }

    /// Whether every recorded step came from Dopri5 (the only tableau with a dense extension here).
    pub fn is_complete(&self) -> bool {
        !self.unsupported
    }

    /// Bytes held by the stored trajectory.
    pub fn bytes(&self) -> usize {
        8 * (self.t0.len() + self.h.len() + self.coeffs.len())
    }

    /// The time span covered.
    pub fn span(&self) -> Option<(f64, f64)> {
        let last = self.t0.len().checked_sub(1)?;
        Some((self.t0[0], self.t0[last] + self.h[last]))
    }

    /// Writes the interpolated state at `t` (clamped to the span) into `out`.
    pub fn eval(&self, t: f64, out: &mut [f64]) {
        let n = self.dim;
        if self.t0.is_empty() {
            return;
        }
        let idx = self.t0.partition_point(|&s| s <= t).saturating_sub(1);
        let theta = ((t - self.t0[idx]) / self.h[idx]).clamp(0.0, 1.0);
        let c = &self.coeffs[idx * 5 * n..(idx + 1) * 5 * n];
        let th1 = 1.0 - theta;
        for (i, o) in out.iter_mut().enumerate().take(n) {
            let (r1, r2, r3, r4, r5) = (c[i], c[n + i], c[2 * n + i], c[3 * n + i], c[4 * n + i]);
            *o = r1 + theta * (r2 + th1 * (r3 + theta * (r4 + th1 * r5)));
        }
    }
}

impl StepObserver for DenseTrajectory {
    fn accept(&mut self, t: f64, h: f64, y0: &[f64], y1: &[f64], k: &[Vec<f64>]) {
        if k.len() != DOPRI5_DENSE.len() {
            self.unsupported = true;
            return;
        }
        let n = self.dim;
        self.t0.push(t);
        self.h.push(h);
        let start = self.coeffs.len();
        self.coeffs.resize(start + 5 * n, 0.0);
        let c = &mut self.coeffs[start..];
        for i in 0..n {
            let ydiff = y1[i] - y0[i];
            let bspl = h * k[0][i] - ydiff;
            c[i] = y0[i];
            c[n + i] = ydiff;
            c[2 * n + i] = bspl;
            c[3 * n + i] = ydiff - h * k[6][i] - bspl;
            let mut d = 0.0;
            for (s, &ds) in DOPRI5_DENSE.iter().enumerate() {
                if ds != 0.0 {
                    d += ds * k[s][i];
                }
            }
            c[4 * n + i] = h * d;
        }
    }
}
