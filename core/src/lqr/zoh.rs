//! Exact zero-order-hold discretisation for an arbitrary interval.

use nalgebra::{DMatrix, DVector};

use super::LqrTask;
use crate::error::{positive, Result};

/// x(t + h) = Φx(t) + Γu for u held constant over [t, t + h]: exact, from exp([[A, B], [0, 0]]·h).
#[derive(Debug, Clone, PartialEq)]
pub struct ZohStep {
    /// The interval h.
    pub h: f64,
    /// State transition e^{Ah}.
    pub phi: DMatrix<f64>,
    /// Input response ∫₀ʰ e^{As} ds B.
    pub gamma: DMatrix<f64>,
}

impl ZohStep {
    /// The exact step of `task` over an interval `h > 0`.
    pub fn new(task: &LqrTask, h: f64) -> Result<Self> {
        positive("h", h)?;
        let (n, m) = (task.n(), task.m());
        let mut block = DMatrix::zeros(n + m, n + m);
        block.view_mut((0, 0), (n, n)).copy_from(&task.a);
        block.view_mut((0, n), (n, m)).copy_from(&task.b);
        let e = (block * h).exp();
        Ok(Self { h, phi: e.view((0, 0), (n, n)).into_owned(), gamma: e.view((0, n), (n, m)).into_owned() })
    }

    /// The state after the interval.
    pub fn apply(&self, x: &DVector<f64>, u: &DVector<f64>) -> DVector<f64> {
        &self.phi * x + &self.gamma * u
    }
}

/// The exact ZOH step for any interval, from binary powers: exp(M·h) = Π exp(M·2^j·q) over
/// the bits of k = ⌊h/q⌋, times exp(M·r) for the remainder r < q by its Taylor series.
///
/// A sim-time plant steps intervals drawn from a latency distribution, so a cache of
/// exponentials never hits and each step cost a 16×16 Padé exponential on (8, 8); this costs
/// a handful of matrix–vector products. Each power is its own exponential (squaring the
/// previous one would double its relative error at every level), so the result is exact to
/// rounding like the exponential's.
#[derive(Debug, Clone)]
pub struct ZohPowers {
    /// M = [[A, B], [0, 0]].
    block: DMatrix<f64>,
    /// exp(M·2^j·q), j = 0..POWERS.
    powers: Vec<DMatrix<f64>>,
    z: DVector<f64>,
    w: DVector<f64>,
    term: DVector<f64>,
}

/// The quantum q = 2^-20 s (≈ 0.95 µs): a power of two, so k and r are exact in f64.
const QUANTUM: f64 = 1.0 / (1u64 << 20) as f64;
/// Powers up to 2^POWERS·q = 1,024 s; a longer interval takes one exponential.
const POWERS: usize = 30;
/// Taylor terms for exp(M·r): with ‖M‖·r ≤ 1e-3 the fifth term is below 1e-17 of the first.
const TAYLOR_TERMS: usize = 4;

impl ZohPowers {
    /// The powers of `task`'s block matrix (POWERS exponentials, once).
    pub fn new(task: &LqrTask) -> Self {
        let (n, m) = (task.n(), task.m());
        let mut block = DMatrix::zeros(n + m, n + m);
        block.view_mut((0, 0), (n, n)).copy_from(&task.a);
        block.view_mut((0, n), (n, m)).copy_from(&task.b);
        let powers = (0..POWERS).map(|j| (&block * (QUANTUM * (1u64 << j) as f64)).exp()).collect();
        let zeros = DVector::zeros(n + m);
        Self { block, powers, z: zeros.clone(), w: zeros.clone(), term: zeros }
    }

    /// x after an interval `h ≥ 0` holding `u`, in place; `false` (x untouched) where h is
    /// beyond the powers, the result is not finite, or ‖M‖·q is too large for the remainder's series.
    pub fn advance(&mut self, x: &mut DVector<f64>, u: &DVector<f64>, h: f64) -> bool {
        let k = (h / QUANTUM).floor();
        let norm_bound = self.block.amax() * self.block.nrows() as f64;
        if !(k >= 0.0 && k < (1u64 << POWERS) as f64) || norm_bound * QUANTUM > 1e-3 {
            return false;
        }
        let k = k as u64;
        let r = h - k as f64 * QUANTUM;
        let n = x.len();
        self.z.rows_mut(0, n).copy_from(x);
        self.z.rows_mut(n, u.len()).copy_from(u);
        for (j, power) in self.powers.iter().enumerate() {
            if k >> j & 1 == 1 {
                self.w.gemv(1.0, power, &self.z, 0.0);
                std::mem::swap(&mut self.z, &mut self.w);
            }
        }
        if r > 0.0 {
            // z ← Σ_i (rM)^i z / i!, the running term in `term`.
            self.term.copy_from(&self.z);
            for i in 1..=TAYLOR_TERMS {
                self.w.gemv(r / i as f64, &self.block, &self.term, 0.0);
                std::mem::swap(&mut self.term, &mut self.w);
                self.z += &self.term;
            }
        }
        if !self.z.iter().all(|v| v.is_finite()) {
            return false;
        }
        x.copy_from(&self.z.rows(0, n));
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Against the exponential of each interval: short, long, one quantum's remainder only,
    /// zero, and beyond the powers (refused).
    #[test]
    fn binary_powers_match_the_exponential_of_each_interval() {
        let task = LqrTask::random(8, 8, 2).unwrap();
        let mut powers = ZohPowers::new(&task);
        let x0 = DVector::from_fn(8, |i, _| (i as f64 * 0.7).sin());
        let u = DVector::from_fn(8, |i, _| (i as f64 * 0.3).cos());
        for h in [0.0, 3e-7, 0.004_321, 0.01, 0.0234, 0.5, 3.7] {
            let mut x = x0.clone();
            assert!(powers.advance(&mut x, &u, h), "h = {h}");
            let exact = if h > 0.0 { ZohStep::new(&task, h).unwrap().apply(&x0, &u) } else { x0.clone() };
            let err = (&x - &exact).amax() / exact.amax().max(1.0);
            assert!(err < 1e-13, "h = {h}: relative error {err:e}");
        }
        let mut x = x0.clone();
        assert!(!powers.advance(&mut x, &u, 2000.0) && x == x0, "beyond 2^30 quanta: refused, x untouched");
    }
}
