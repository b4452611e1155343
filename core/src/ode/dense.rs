//! Dense output: the forward trajectory kept per accepted step and interpolated anywhere.

use super::tableau::DOPRI5_DENSE;
use super::{combine, StepObserver};

/// The continuous solution of a Dopri5 solve: five coefficient vectors per accepted step.
///
/// This is the adjoint's checkpoint store: its size grows with the number of *accepted
/// steps* the adaptive solver chose, never with a control interval dt.
#[derive(Debug, Default, Clone)]
pub struct DenseTrajectory {
    dim: usize,
    t0: Vec<f64>,
    h: Vec<f64>,
    /// Five rows of `dim` per step; longer than the steps need after a reset, so a solve
    /// writes over the last one's instead of zero-filling each step's rows first.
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
        self.t0.clear();
        self.h.clear();
        if dim != self.dim {
            self.coeffs.clear();
        }
        self.dim = dim;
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
        8 * (self.t0.len() + self.h.len() + 5 * self.dim * self.t0.len())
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
        let (r1, rest) = c.split_at(n);
        let (r2, rest) = rest.split_at(n);
        let (r3, rest) = rest.split_at(n);
        let (r4, r5) = rest.split_at(n);
        #[cfg(target_arch = "x86_64")]
        if crate::kernels::KernelPath::avx512() {
            // SAFETY: the detected path's CPU has AVX-512F.
            return unsafe { interpolate_avx512(theta, [r1, r2, r3, r4, r5], &mut out[..n]) };
        }
        #[cfg(target_arch = "x86_64")]
        if crate::kernels::KernelPath::avx2() {
            // SAFETY: the detected path's CPU has AVX2.
            return unsafe { interpolate_avx2(theta, [r1, r2, r3, r4, r5], &mut out[..n]) };
        }
        interpolate::<false>(theta, [r1, r2, r3, r4, r5], &mut out[..n]);
    }
}

/// Hairer's quartic in θ from a step's five coefficient rows, into `out`: Horner's scheme,
/// each step one FMA on the FMA paths (the same bits on AVX2 and AVX-512), a multiply and an
/// add on the portable one.
#[inline(always)]
fn interpolate<const FMA: bool>(theta: f64, [r1, r2, r3, r4, r5]: [&[f64]; 5], out: &mut [f64]) {
    let th1 = 1.0 - theta;
    let madd = |x: f64, s: f64, acc: f64| if FMA { x.mul_add(s, acc) } else { acc + s * x };
    // Five rows zipped, so the loop has no bounds checks and vectorises.
    let rows = r1.iter().zip(r2).zip(r3).zip(r4).zip(r5);
    for (o, ((((r1, r2), r3), r4), r5)) in out.iter_mut().zip(rows) {
        *o = madd(madd(madd(madd(*r5, th1, *r4), theta, *r3), th1, *r2), theta, *r1);
    }
}

/// [`interpolate`] compiled for AVX2 + FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn interpolate_avx2(theta: f64, rows: [&[f64]; 5], out: &mut [f64]) {
    interpolate::<true>(theta, rows, out)
}

/// [`interpolate`] compiled for AVX-512 (eight lanes).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
unsafe fn interpolate_avx512(theta: f64, rows: [&[f64]; 5], out: &mut [f64]) {
    interpolate::<true>(theta, rows, out)
}

/// A step's first four coefficient rows from its ends: y0, y1, F(y0) and F(y1).
#[inline(always)]
fn spline_rows(h: f64, [y0, y1, k0, k6]: [&[f64]; 4], [c0, c1, c2, c3]: [&mut [f64]; 4]) {
    let rows = c0.iter_mut().zip(c1.iter_mut()).zip(c2.iter_mut()).zip(c3.iter_mut());
    for (i, (((c0, c1), c2), c3)) in rows.enumerate() {
        let ydiff = y1[i] - y0[i];
        let bspl = h * k0[i] - ydiff;
        *c0 = y0[i];
        *c1 = ydiff;
        *c2 = bspl;
        *c3 = ydiff - h * k6[i] - bspl;
    }
}

/// [`spline_rows`] compiled for AVX-512 (the same rounding).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2")]
unsafe fn spline_rows_avx512(h: f64, ends: [&[f64]; 4], rows: [&mut [f64]; 4]) {
    spline_rows(h, ends, rows)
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
        let start = (self.t0.len() - 1) * 5 * n;
        if self.coeffs.len() < start + 5 * n {
            self.coeffs.resize(start + 5 * n, 0.0);
        }
        let c = &mut self.coeffs[start..start + 5 * n];
        let (c0, rest) = c.split_at_mut(n);
        let (c1, rest) = rest.split_at_mut(n);
        let (c2, rest) = rest.split_at_mut(n);
        let (c3, c4) = rest.split_at_mut(n);
        let ends = [&y0[..n], &y1[..n], &k[0][..n], &k[6][..n]];
        #[cfg(target_arch = "x86_64")]
        if crate::kernels::KernelPath::avx512() {
            // SAFETY: the detected path's CPU has AVX-512F.
            unsafe { spline_rows_avx512(h, ends, [c0, c1, c2, c3]) };
        } else {
            spline_rows(h, ends, [c0, c1, c2, c3]);
        }
        #[cfg(not(target_arch = "x86_64"))]
        spline_rows(h, ends, [c0, c1, c2, c3]);
        let mut terms = [(0.0, &[][..]); 7];
        let mut len = 0;
        for (s, &ds) in DOPRI5_DENSE.iter().enumerate() {
            if ds != 0.0 {
                terms[len] = (ds, &k[s][..n]);
                len += 1;
            }
        }
        combine(c4, None, &terms[..len]);
        c4.iter_mut().for_each(|d| *d *= h);
    }
}
