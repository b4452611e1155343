//! The AVX-512F register block, written with intrinsics as the AVX2 one is (`avx2`): each
//! column's rows in zmm accumulators, B's entry broadcast. With 32 registers a block can hold
//! 32×4, and an 8-row product 8×8: eight or sixteen independent FMA chains, enough to hide the
//! FMA's latency on both ports (the compiler's 16×4 reached 8 on tall products, 4 on short ones).

use std::arch::x86_64::{
    __m512d, _mm512_add_pd, _mm512_fmadd_pd, _mm512_loadu_pd, _mm512_mul_pd, _mm512_set1_pd, _mm512_setzero_pd,
    _mm512_storeu_pd,
};

/// One (8·V)×C block of c = α·a·b + β·c at rows i.., columns j.. (column-major; with `BT`, B
/// read from Bᵀ stored column-major).
///
/// # Safety
/// The CPU must support AVX-512F.
#[inline]
#[target_feature(enable = "avx512f,avx2,fma")]
pub(super) unsafe fn block<const BT: bool, const V: usize, const C: usize>(
    alpha: f64,
    a: &[f64],
    b: &[f64],
    beta: f64,
    c: &mut [f64],
    (rows, inner, cols): (usize, usize, usize),
    (i, j): (usize, usize),
) {
    let r = 8 * V;
    // Every index below is inside these bounds, checked once here rather than per load.
    assert!(i + r <= rows && j + C <= cols && a.len() >= rows * inner && b.len() >= inner * cols);
    assert!(c.len() >= rows * cols);
    let mut acc = [[_mm512_setzero_pd(); V]; C];
    let (pa, pb) = (a.as_ptr(), b.as_ptr());
    for k in 0..inner {
        let col = pa.add(k * rows + i);
        let av: [__m512d; V] = std::array::from_fn(|v| _mm512_loadu_pd(col.add(8 * v)));
        for (cc, lanes) in acc.iter_mut().enumerate() {
            let at = if BT { k * cols + j + cc } else { (j + cc) * inner + k };
            let bv = _mm512_set1_pd(*pb.add(at));
            for (lane, a) in lanes.iter_mut().zip(&av) {
                *lane = _mm512_fmadd_pd(*a, bv, *lane);
            }
        }
    }
    let (va, vb) = (_mm512_set1_pd(alpha), _mm512_set1_pd(beta));
    for (cc, lanes) in acc.iter().enumerate() {
        let out = c.as_mut_ptr().add((j + cc) * rows + i);
        for (v, lane) in lanes.iter().enumerate() {
            let scaled = _mm512_mul_pd(va, *lane);
            let value = if beta == 0.0 {
                scaled
            } else {
                _mm512_add_pd(scaled, _mm512_mul_pd(vb, _mm512_loadu_pd(out.add(8 * v))))
            };
            _mm512_storeu_pd(out.add(8 * v), value);
        }
    }
}
