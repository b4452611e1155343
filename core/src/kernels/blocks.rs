//! The register blocks written with intrinsics, one macro for AVX2 and AVX-512.
//!
//! LLVM vectorised the portable block across the wrong axis on AVX2 (shuffles and scalar FMAs in
//! the inner loop, perf: the kernel at 77 % of the FMA peak), and its AVX-512 16×4 kept too few
//! FMA chains: these keep each column's rows in vector accumulators and broadcast B's entry, as
//! a BLAS micro-kernel does. AVX2 takes 8×4 (eight chains; 12×4 and 16×3 measured no faster);
//! AVX-512, with 32 registers, 24×8, 16×8 and 8×8 where eight columns are left (24 chains in 28
//! registers: each column of A loaded once for all eight), else 32×4 and 16×4 (enough chains
//! to hide the FMA's latency on both ports). Each entry is one FMA chain over k in order, on
//! either path: bit-identical.

/// `block::<BT, V, C>`: one (W·V)×C block of c = α·a·b + β·c at rows i.., columns j..
/// (column-major; with `BT`, B read from Bᵀ stored column-major), W doubles to a register.
macro_rules! register_block {
    ($features:literal, $lanes:literal, $vec:ty, $zero:ident, $load:ident, $store:ident, $set1:ident, $fmadd:ident, $mul:ident, $add:ident) => {
        /// One block (see the module).
        ///
        /// # Safety
        /// The CPU must support the features this is compiled for.
        #[inline]
        #[target_feature(enable = $features)]
        pub(in crate::kernels) unsafe fn block<const BT: bool, const V: usize, const C: usize>(
            alpha: f64,
            a: &[f64],
            b: &[f64],
            beta: f64,
            c: &mut [f64],
            (rows, inner, cols): (usize, usize, usize),
            (i, j): (usize, usize),
        ) {
            let r = $lanes * V;
            // Every index below is inside these bounds, checked once here rather than per load.
            assert!(i + r <= rows && j + C <= cols && a.len() >= rows * inner && b.len() >= inner * cols);
            assert!(c.len() >= rows * cols);
            let mut acc = [[$zero(); V]; C];
            let (pa, pb) = (a.as_ptr(), b.as_ptr());
            for k in 0..inner {
                let col = pa.add(k * rows + i);
                let av: [$vec; V] = std::array::from_fn(|v| $load(col.add($lanes * v)));
                for (cc, lanes) in acc.iter_mut().enumerate() {
                    let at = if BT { k * cols + j + cc } else { (j + cc) * inner + k };
                    let bv = $set1(*pb.add(at));
                    for (lane, a) in lanes.iter_mut().zip(&av) {
                        *lane = $fmadd(*a, bv, *lane);
                    }
                }
            }
            let (va, vb) = ($set1(alpha), $set1(beta));
            for (cc, lanes) in acc.iter().enumerate() {
                let out = c.as_mut_ptr().add((j + cc) * rows + i);
                for (v, lane) in lanes.iter().enumerate() {
                    let scaled = $mul(va, *lane);
                    let value = if beta == 0.0 { scaled } else { $add(scaled, $mul(vb, $load(out.add($lanes * v)))) };
                    $store(out.add($lanes * v), value);
                }
            }
        }
    };
}

/// AVX2 + FMA: four doubles to a ymm register.
pub(super) mod avx2 {
    use std::arch::x86_64::{
        __m256d, _mm256_add_pd, _mm256_fmadd_pd, _mm256_loadu_pd, _mm256_mul_pd, _mm256_set1_pd, _mm256_setzero_pd,
        _mm256_storeu_pd,
    };
    register_block!(
        "avx2,fma",
        4,
        __m256d,
        _mm256_setzero_pd,
        _mm256_loadu_pd,
        _mm256_storeu_pd,
        _mm256_set1_pd,
        _mm256_fmadd_pd,
        _mm256_mul_pd,
        _mm256_add_pd
    );
}

/// AVX-512F: eight doubles to a zmm register.
pub(super) mod avx512 {
    use std::arch::x86_64::{
        __m512d, _mm512_add_pd, _mm512_fmadd_pd, _mm512_loadu_pd, _mm512_mul_pd, _mm512_set1_pd, _mm512_setzero_pd,
        _mm512_storeu_pd,
    };
    register_block!(
        "avx512f,avx2,fma",
        8,
        __m512d,
        _mm512_setzero_pd,
        _mm512_loadu_pd,
        _mm512_storeu_pd,
        _mm512_set1_pd,
        _mm512_fmadd_pd,
        _mm512_mul_pd,
        _mm512_add_pd
    );
}
