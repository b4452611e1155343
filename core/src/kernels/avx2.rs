//! The AVX2 + FMA register block, written with intrinsics.
//!
//! LLVM vectorised the portable block across the wrong axis here (shuffles and scalar FMAs in
//! the inner loop, perf: the kernel at 77 % of the FMA peak); this one keeps each column's
//! R rows in R/4 ymm accumulators and broadcasts B's entry, as a BLAS micro-kernel does.

use std::arch::x86_64::{
    __m256d, _mm256_add_pd, _mm256_broadcast_sd, _mm256_fmadd_pd, _mm256_loadu_pd, _mm256_mul_pd, _mm256_set1_pd,
    _mm256_setzero_pd, _mm256_storeu_pd,
};

/// One (4·V)×4 block of c = α·a·b + β·c at rows i.., columns j.. (column-major; with `BT`, B
/// read from Bᵀ stored column-major).
///
/// # Safety
/// The CPU must support AVX2 and FMA.
#[inline]
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn block<const BT: bool, const V: usize>(
    alpha: f64,
    a: &[f64],
    b: &[f64],
    beta: f64,
    c: &mut [f64],
    (rows, inner, cols): (usize, usize, usize),
    (i, j): (usize, usize),
) {
    const C: usize = 4;
    let r = 4 * V;
    // Every index below is inside these bounds, checked once here rather than per load.
    assert!(i + r <= rows && j + C <= cols && a.len() >= rows * inner && b.len() >= inner * cols);
    assert!(c.len() >= rows * cols);
    let mut acc = [[_mm256_setzero_pd(); V]; C];
    let (pa, pb) = (a.as_ptr(), b.as_ptr());
    for k in 0..inner {
        let col = pa.add(k * rows + i);
        let av: [__m256d; V] = std::array::from_fn(|v| _mm256_loadu_pd(col.add(4 * v)));
        for (cc, lanes) in acc.iter_mut().enumerate() {
            let at = if BT { k * cols + j + cc } else { (j + cc) * inner + k };
            let bv = _mm256_broadcast_sd(&*pb.add(at));
            for (lane, a) in lanes.iter_mut().zip(&av) {
                *lane = _mm256_fmadd_pd(*a, bv, *lane);
            }
        }
    }
    let (va, vb) = (_mm256_set1_pd(alpha), _mm256_set1_pd(beta));
    for (cc, lanes) in acc.iter().enumerate() {
        let out = c.as_mut_ptr().add((j + cc) * rows + i);
        for (v, lane) in lanes.iter().enumerate() {
            let scaled = _mm256_mul_pd(va, *lane);
            let value = if beta == 0.0 {
                scaled
            } else {
                _mm256_add_pd(scaled, _mm256_mul_pd(vb, _mm256_loadu_pd(out.add(4 * v))))
            };
            _mm256_storeu_pd(out.add(4 * v), value);
        }
    }
}
