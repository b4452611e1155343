//! Column-wise dot products, summed exactly as nalgebra's `dot` sums a column.
//!
//! The closed loop's stage cost is one dot per column of the batch, twice per right-hand side:
//! through nalgebra, built for SSE2 and called per column, 6 % of an (8, 8) gradient. These
//! take all columns in one call on the widest path and keep nalgebra's order (eight lanes over
//! the rows, the lanes paired 0+4, 1+5, 2+6, 3+7 into the sum, then the remainder), so the
//! results are the bits they replace.

use nalgebra::{Dyn, Matrix, RawStorage};

use super::{contiguous, KernelPath};

/// out[j] = a[:, j] · b[:, j] for every column j (a and b of the same shape).
pub fn column_dots<SA, SB>(a: &Matrix<f64, Dyn, Dyn, SA>, b: &Matrix<f64, Dyn, Dyn, SB>, out: &mut [f64])
where
    SA: RawStorage<f64, Dyn, Dyn>,
    SB: RawStorage<f64, Dyn, Dyn>,
{
    assert_eq!(a.shape(), b.shape(), "shapes of the column dots");
    assert_eq!(out.len(), a.ncols(), "one dot per column");
    let (Some((ad, rows, _)), Some((bd, _, _))) = (contiguous(a), contiguous(b)) else {
        for (j, o) in out.iter_mut().enumerate() {
            *o = a.column(j).dot(&b.column(j));
        }
        return;
    };
    #[cfg(target_arch = "x86_64")]
    if KernelPath::avx512() {
        // SAFETY: the detected path's CPU has AVX-512F.
        return unsafe { dots_avx512(ad, bd, rows, out) };
    }
    #[cfg(target_arch = "x86_64")]
    if KernelPath::avx2() {
        // SAFETY: the detected path's CPU has AVX2.
        return unsafe { dots_avx2(ad, bd, rows, out) };
    }
    dots_any(ad, bd, rows, out)
}

/// The eight lanes in one zmm register; LLVM kept the portable copy's lanes in four xmm ones.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2")]
unsafe fn dots_avx512(a: &[f64], b: &[f64], rows: usize, out: &mut [f64]) {
    use std::arch::x86_64::*;
    let full = rows / 8 * 8;
    for (j, o) in out.iter_mut().enumerate() {
        let (a, b) = (&a[j * rows..(j + 1) * rows], &b[j * rows..(j + 1) * rows]);
        let mut acc = _mm512_setzero_pd();
        for i in (0..full).step_by(8) {
            // SAFETY: i + 8 <= full <= rows, the length of both columns.
            let (x, y) = unsafe { (_mm512_loadu_pd(a.as_ptr().add(i)), _mm512_loadu_pd(b.as_ptr().add(i))) };
            acc = _mm512_add_pd(acc, _mm512_mul_pd(x, y));
        }
        let pairs = _mm256_add_pd(_mm512_castpd512_pd256(acc), _mm512_extractf64x4_pd(acc, 1));
        *o = finish(store4(pairs), &a[full..], &b[full..]);
    }
}

/// The eight lanes in two ymm registers.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn dots_avx2(a: &[f64], b: &[f64], rows: usize, out: &mut [f64]) {
    use std::arch::x86_64::*;
    let full = rows / 8 * 8;
    for (j, o) in out.iter_mut().enumerate() {
        let (a, b) = (&a[j * rows..(j + 1) * rows], &b[j * rows..(j + 1) * rows]);
        let (mut low, mut high) = (_mm256_setzero_pd(), _mm256_setzero_pd());
        for i in (0..full).step_by(8) {
            // SAFETY: i + 8 <= full <= rows, the length of both columns.
            unsafe {
                let (pa, pb) = (a.as_ptr().add(i), b.as_ptr().add(i));
                low = _mm256_add_pd(low, _mm256_mul_pd(_mm256_loadu_pd(pa), _mm256_loadu_pd(pb)));
                high = _mm256_add_pd(high, _mm256_mul_pd(_mm256_loadu_pd(pa.add(4)), _mm256_loadu_pd(pb.add(4))));
            }
        }
        *o = finish(store4(_mm256_add_pd(low, high)), &a[full..], &b[full..]);
    }
}

/// A ymm register's four doubles (here the lane pairs 0+4, 1+5, 2+6, 3+7).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
pub(crate) fn store4(v: std::arch::x86_64::__m256d) -> [f64; 4] {
    let mut out = [0.0; 4];
    // SAFETY: four doubles into an array of four.
    unsafe { std::arch::x86_64::_mm256_storeu_pd(out.as_mut_ptr(), v) };
    out
}

/// nalgebra's last steps: the lane pairs into the sum in order, then the remainder.
#[inline(always)]
fn finish(pairs: [f64; 4], a_rest: &[f64], b_rest: &[f64]) -> f64 {
    let mut res = 0.0;
    for p in pairs {
        res += p;
    }
    for (x, y) in a_rest.iter().zip(b_rest) {
        res += x * y;
    }
    res
}

#[inline(always)]
fn dots_any(a: &[f64], b: &[f64], rows: usize, out: &mut [f64]) {
    for (j, o) in out.iter_mut().enumerate() {
        let (a, b) = (&a[j * rows..(j + 1) * rows], &b[j * rows..(j + 1) * rows]);
        let mut acc = [0.0f64; 8];
        let (a8, b8) = (a.chunks_exact(8), b.chunks_exact(8));
        let (a_rest, b_rest) = (a8.remainder(), b8.remainder());
        for (ca, cb) in a8.zip(b8) {
            for l in 0..8 {
                acc[l] += ca[l] * cb[l];
            }
        }
        let pairs = [acc[0] + acc[4], acc[1] + acc[5], acc[2] + acc[6], acc[3] + acc[7]];
        let res = finish(pairs, a_rest, b_rest);
        *o = res;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DMatrix;

    #[test]
    fn column_dots_are_nalgebras_bit_for_bit() {
        for (rows, cols) in [(1, 1), (3, 2), (7, 5), (8, 8), (9, 3), (17, 4), (64, 8), (72, 2)] {
            let f = |s: f64| {
                DMatrix::from_fn(rows, cols, |i, j| {
                    ((i as f64 * 1.3 + j as f64 * 0.7 + s).sin() * 10.0).exp() * (i as f64 - 3.5)
                })
            };
            let (a, b) = (f(0.0), f(1.0));
            let mut out = vec![f64::NAN; cols];
            column_dots(&a, &b, &mut out);
            for j in 0..cols {
                assert_eq!(out[j].to_bits(), a.column(j).dot(&b.column(j)).to_bits(), "{rows}×{cols}, column {j}");
            }
            // Every copy this CPU can run, not only the detected one.
            let mut each = vec![f64::NAN; cols];
            dots_any(a.as_slice(), b.as_slice(), rows, &mut each);
            assert_eq!(each, out, "portable {rows}×{cols}");
            #[cfg(target_arch = "x86_64")]
            if KernelPath::Avx2Fma.is_supported() {
                // SAFETY: the CPU has AVX2 (checked).
                unsafe { dots_avx2(a.as_slice(), b.as_slice(), rows, &mut each) };
                assert_eq!(each, out, "avx2 {rows}×{cols}");
            }
            #[cfg(target_arch = "x86_64")]
            if KernelPath::Avx512Fma.is_supported() {
                // SAFETY: the CPU has AVX-512F (checked).
                unsafe { dots_avx512(a.as_slice(), b.as_slice(), rows, &mut each) };
                assert_eq!(each, out, "avx512 {rows}×{cols}");
            }
            // A view that is not contiguous takes nalgebra's own path.
            let (wide_a, wide_b) = (f(2.0).insert_rows(rows, 1, 0.5), f(3.0).insert_rows(rows, 1, 0.5));
            let (va, vb) = (wide_a.rows(0, rows), wide_b.rows(0, rows));
            column_dots(&va, &vb, &mut out);
            for j in 0..cols {
                assert_eq!(out[j].to_bits(), va.column(j).dot(&vb.column(j)).to_bits(), "view {rows}×{cols}");
            }
        }
    }
}
