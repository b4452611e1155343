//! Per-column scalings of a batch, on the widest path.
//!
//! The VJP scales each column of its 512-entry cotangents by that column's cost cotangent;
//! through nalgebra's column iterators, built for SSE2, it was 3.6 % of a (64, 8) gradient.
//! The same operations on the same entries: the bits do not depend on the path.

use nalgebra::{DMatrixView, DMatrixViewMut};

use super::{contiguous, contiguous_mut, KernelPath};

/// out[:, j] = (α·x[:, j])·c[j].
pub fn scaled_columns(alpha: f64, x: &DMatrixView<f64>, c: &[f64], out: &mut DMatrixViewMut<f64>) {
    assert_eq!(x.shape(), out.shape(), "shapes of the scaled columns");
    assert_eq!(c.len(), x.ncols(), "one factor per column");
    if let (Some((xd, rows, _)), Some((od, _, _))) = (contiguous(x), contiguous_mut(out)) {
        #[cfg(target_arch = "x86_64")]
        if KernelPath::avx512() {
            // SAFETY: the detected path's CPU has AVX-512F.
            return unsafe { scaled_avx512(alpha, xd, rows, c, od) };
        }
        return scaled_any(alpha, xd, rows, c, od);
    }
    for ((mut o, x), &cj) in out.column_iter_mut().zip(x.column_iter()).zip(c) {
        o.zip_apply(&x, |o, x| *o = (alpha * x) * cj);
    }
}

/// m[:, j] *= c[j].
pub fn scale_columns(m: &mut DMatrixViewMut<f64>, c: &[f64]) {
    assert_eq!(c.len(), m.ncols(), "one factor per column");
    if let Some((md, rows, _)) = contiguous_mut(m) {
        #[cfg(target_arch = "x86_64")]
        if KernelPath::avx512() {
            // SAFETY: the detected path's CPU has AVX-512F.
            return unsafe { scale_avx512(md, rows, c) };
        }
        return scale_any(md, rows, c);
    }
    for (j, &cj) in c.iter().enumerate() {
        m.column_mut(j).scale_mut(cj);
    }
}

#[inline(always)]
fn scaled_any(alpha: f64, x: &[f64], rows: usize, c: &[f64], out: &mut [f64]) {
    for ((o, x), &cj) in out.chunks_exact_mut(rows.max(1)).zip(x.chunks_exact(rows.max(1))).zip(c) {
        for (o, x) in o.iter_mut().zip(x) {
            *o = (alpha * x) * cj;
        }
    }
}

#[inline(always)]
fn scale_any(m: &mut [f64], rows: usize, c: &[f64]) {
    for (col, &cj) in m.chunks_exact_mut(rows.max(1)).zip(c) {
        col.iter_mut().for_each(|v| *v *= cj);
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2")]
unsafe fn scaled_avx512(alpha: f64, x: &[f64], rows: usize, c: &[f64], out: &mut [f64]) {
    scaled_any(alpha, x, rows, c, out)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2")]
unsafe fn scale_avx512(m: &mut [f64], rows: usize, c: &[f64]) {
    scale_any(m, rows, c)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DMatrix;

    #[test]
    fn column_scalings_are_nalgebras_bit_for_bit() {
        for (rows, cols) in [(1, 1), (8, 8), (64, 8), (9, 3)] {
            let x = DMatrix::from_fn(rows, cols, |i, j| ((i * 7 + j) as f64 * 0.31).sin() * 1e3);
            let c: Vec<f64> = (0..cols).map(|j| 1.0 / (j as f64 + 3.0)).collect();
            let mut out = DMatrix::zeros(rows, cols);
            scaled_columns(2.0, &x.as_view(), &c, &mut out.as_view_mut());
            let mut scaled = x.clone();
            scale_columns(&mut scaled.as_view_mut(), &c);
            for j in 0..cols {
                for i in 0..rows {
                    assert_eq!(out[(i, j)].to_bits(), ((2.0 * x[(i, j)]) * c[j]).to_bits());
                    assert_eq!(scaled[(i, j)].to_bits(), (x[(i, j)] * c[j]).to_bits());
                }
            }
        }
    }
}
