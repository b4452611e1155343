//! Small dense matrix products for the right-hand-side hot path.
//!
//! The products inside every ODE right-hand side are skinny (64×64 times 64×8). A blocked
//! BLAS kernel repacks the constant left matrix on every call, which cost as much as the
//! arithmetic here (measured with perf: 21 % of a gradient in `pack`), and nalgebra's
//! `gemm_tr` falls back to dot products. These kernels keep a register block (8×4 with AVX2,
//! up to 24×8 with AVX-512, both written with intrinsics in `blocks`; 8×4 portable) and read the operands in place, a transposed right operand too (a transposed
//! left one is copied once per call); on x86-64 the feature-gated copy is chosen at run time.

use std::cell::RefCell;

#[cfg(target_arch = "x86_64")]
mod blocks;
mod columns;
mod dots;
mod path;

#[cfg(target_arch = "x86_64")]
use blocks::{avx2, avx512};
pub use columns::{scale_columns, scaled_columns};
pub use dots::column_dots;
#[cfg(target_arch = "x86_64")]
pub(crate) use dots::store4;
pub use path::KernelPath;

/// `gemm_body`'s register blocks: the portable ones only, or also the intrinsic ones.
const PORTABLE: u8 = 0;
const AVX2: u8 = 1;
const AVX512: u8 = 2;

use nalgebra::{Dyn, Matrix, RawStorage, RawStorageMut};

/// A column-major matrix operand read in place.
type Operand<'a> = (&'a [f64], usize, usize);

/// `m`'s entries as one column-major slice, when they are contiguous.
pub(crate) fn contiguous<S: RawStorage<f64, Dyn, Dyn>>(m: &Matrix<f64, Dyn, Dyn, S>) -> Option<Operand<'_>> {
    let (rows, cols) = m.shape();
    let (rs, cs) = m.strides();
    if rs == 1 && (cs == rows || cols <= 1) {
        // SAFETY: unit row stride and column stride == rows means the rows·cols entries are
        // one contiguous allocation owned by `m`, borrowed for the returned lifetime.
        Some((unsafe { std::slice::from_raw_parts(m.as_ptr(), rows * cols) }, rows, cols))
    } else {
        None
    }
}

/// `m`'s entries as one column-major slice, when they are contiguous.
pub(crate) fn contiguous_mut<S: RawStorageMut<f64, Dyn, Dyn>>(
    m: &mut Matrix<f64, Dyn, Dyn, S>,
) -> Option<(&mut [f64], usize, usize)> {
    let (rows, cols) = m.shape();
    let (rs, cs) = m.strides();
    if rs == 1 && (cs == rows || cols <= 1) {
        // SAFETY: as in `contiguous`, with the unique borrow of `m`.
        Some((unsafe { std::slice::from_raw_parts_mut(m.as_mut_ptr(), rows * cols) }, rows, cols))
    } else {
        None
    }
}

#[inline(always)]
fn madd<const FMA: bool>(a: f64, b: f64, c: f64) -> f64 {
    if FMA {
        a.mul_add(b, c)
    } else {
        a * b + c
    }
}

/// B[k, col] of the product: B itself (column-major, inner×cols) or, with `BT`, read from Bᵀ
/// stored column-major (cols×inner), so a transposed operand is never copied.
#[inline(always)]
fn b_at<const BT: bool>(b: &[f64], inner: usize, cols: usize, k: usize, col: usize) -> f64 {
    if BT {
        b[k * cols + col]
    } else {
        b[col * inner + k]
    }
}

/// One R×C block of c = α·a·b + β·c at rows i.., columns j.. (column-major slices).
#[inline(always)]
fn block<const FMA: bool, const BT: bool, const R: usize, const C: usize>(
    alpha: f64,
    a: &[f64],
    b: &[f64],
    beta: f64,
    c: &mut [f64],
    (rows, inner, cols): (usize, usize, usize),
    (i, j): (usize, usize),
) {
    let mut acc = [[0.0f64; R]; C];
    let bcols: [&[f64]; C] =
        std::array::from_fn(|cc| if BT { &b[..0] } else { &b[(j + cc) * inner..(j + cc + 1) * inner] });
    for k in 0..inner {
        let acol: &[f64; R] = a[k * rows + i..k * rows + i + R].try_into().expect("block height");
        let bv: [f64; C] = if BT {
            b[k * cols + j..k * cols + j + C].try_into().expect("block width")
        } else {
            std::array::from_fn(|cc| bcols[cc][k])
        };
        for cc in 0..C {
            for r in 0..R {
                acc[cc][r] = madd::<FMA>(acol[r], bv[cc], acc[cc][r]);
            }
        }
    }
    for (cc, column) in acc.iter().enumerate() {
        let out = &mut c[(j + cc) * rows + i..(j + cc) * rows + i + R];
        for (o, v) in out.iter_mut().zip(column) {
            *o = if beta == 0.0 { alpha * v } else { alpha * v + beta * *o };
        }
    }
}

/// c = α·a·b + β·c for column-major slices: a is rows×inner, b inner×cols, c rows×cols.
///
/// Full R×C register blocks first, then 8-row blocks, then single entries.
#[inline(always)]
fn gemm_body<const FMA: bool, const BT: bool, const R: usize, const C: usize, const SIMD: u8>(
    alpha: f64,
    a: &[f64],
    b: &[f64],
    beta: f64,
    c: &mut [f64],
    dims: Dims,
) {
    let (rows, inner, cols) = dims;
    let mut j = 0;
    while j < cols {
        // AVX-512 also takes 8 columns at once, so an 8-row product has 8 FMA chains.
        let width = if SIMD == AVX512 && cols - j >= 8 {
            8
        } else if cols - j >= C {
            C
        } else {
            1
        };
        let mut i = 0;
        while i < rows {
            let left = rows - i;
            let height = if SIMD == AVX512 && width >= 4 && left >= 8 {
                // SAFETY: SIMD is AVX512 only in `gemm_avx512`, whose caller checked the CPU.
                #[cfg(target_arch = "x86_64")]
                unsafe {
                    avx512_rows::<BT>(alpha, a, b, beta, c, dims, (i, j, width))
                }
                #[cfg(not(target_arch = "x86_64"))]
                unreachable!("AVX-512 blocks exist on x86-64 only")
            } else if SIMD == AVX2 && width == 4 && left >= 8 {
                #[cfg(target_arch = "x86_64")]
                // SAFETY: SIMD is AVX2 only in `gemm_avx2`, whose caller checked the CPU.
                unsafe {
                    avx2::block::<BT, 2, 4>(alpha, a, b, beta, c, dims, (i, j))
                };
                8
            } else if width == C && left >= R {
                block::<FMA, BT, R, C>(alpha, a, b, beta, c, dims, (i, j));
                R
            } else if width == C && left >= 8 {
                block::<FMA, BT, 8, C>(alpha, a, b, beta, c, dims, (i, j));
                8
            } else if width == 1 && left >= 8 {
                block::<FMA, BT, 8, 1>(alpha, a, b, beta, c, dims, (i, j));
                8
            } else {
                // Fewer than 8 rows left (a network's 1–3 outputs): each column's dot products
                // in four independent chains over k, so they are not one FMA latency per term.
                for cc in j..j + width {
                    let mut acc = [[0.0f64; 8]; 4];
                    let mut k = 0;
                    while k + 4 <= inner {
                        for (q, lane) in acc.iter_mut().enumerate() {
                            let acol = &a[(k + q) * rows + i..(k + q) * rows + rows];
                            let bv = b_at::<BT>(b, inner, cols, k + q, cc);
                            for (r, v) in acol.iter().enumerate() {
                                lane[r] = madd::<FMA>(*v, bv, lane[r]);
                            }
                        }
                        k += 4;
                    }
                    for kk in k..inner {
                        let bv = b_at::<BT>(b, inner, cols, kk, cc);
                        for (r, v) in a[kk * rows + i..kk * rows + rows].iter().enumerate() {
                            acc[0][r] = madd::<FMA>(*v, bv, acc[0][r]);
                        }
                    }
                    for r in 0..left {
                        let sum = (acc[0][r] + acc[1][r]) + (acc[2][r] + acc[3][r]);
                        let out = &mut c[cc * rows + i + r];
                        *out = if beta == 0.0 { alpha * sum } else { alpha * sum + beta * *out };
                    }
                }
                left
            };
            i += height;
        }
        j += width;
    }
}

/// One AVX-512 block at rows i.., columns j.. of a `width`-column strip (8 or 4), its height
/// returned.
///
/// 24×8 reads each column of A once for all eight (89 % of the FMA peak on a 64×64·64×8
/// product against 32×4's 75 %); the rows it leaves go in 16s, never a lone 8-row block where 16
/// rows could take them.
///
/// # Safety
/// The CPU must support AVX-512F and FMA; at least 8 rows must be left.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn avx512_rows<const BT: bool>(
    alpha: f64,
    a: &[f64],
    b: &[f64],
    beta: f64,
    c: &mut [f64],
    dims: Dims,
    (i, j, width): (usize, usize, usize),
) -> usize {
    let left = dims.0 - i;
    let height = match (width, left) {
        (8, 32) => 16,
        (8, 24..) => 24,
        (_, 32..) => 32,
        (_, 16..) => 16,
        _ => 8,
    };
    // SAFETY: the caller guarantees the CPU's features.
    unsafe {
        match (width, height) {
            (8, 24) => avx512::block::<BT, 3, 8>(alpha, a, b, beta, c, dims, (i, j)),
            (8, 16) => avx512::block::<BT, 2, 8>(alpha, a, b, beta, c, dims, (i, j)),
            (8, _) => avx512::block::<BT, 1, 8>(alpha, a, b, beta, c, dims, (i, j)),
            (_, 32) => avx512::block::<BT, 4, 4>(alpha, a, b, beta, c, dims, (i, j)),
            (_, 16) => avx512::block::<BT, 2, 4>(alpha, a, b, beta, c, dims, (i, j)),
            _ => avx512::block::<BT, 1, 4>(alpha, a, b, beta, c, dims, (i, j)),
        }
    }
    height
}

/// The shape of c = α·a·b + β·c: (rows, inner, cols).
type Dims = (usize, usize, usize);

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn gemm_avx2<const BT: bool>(alpha: f64, a: &[f64], b: &[f64], beta: f64, c: &mut [f64], dims: Dims) {
    gemm_body::<true, BT, 8, 4, AVX2>(alpha, a, b, beta, c, dims)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
unsafe fn gemm_avx512<const BT: bool>(alpha: f64, a: &[f64], b: &[f64], beta: f64, c: &mut [f64], dims: Dims) {
    gemm_body::<true, BT, 16, 4, AVX512>(alpha, a, b, beta, c, dims);
}

/// An 8×k·k×8 product: one block, in a function of its own so a small product does not pay
/// the general kernel's prologue.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
unsafe fn gemm_avx512_8x8<const BT: bool>(alpha: f64, a: &[f64], b: &[f64], beta: f64, c: &mut [f64], dims: Dims) {
    unsafe { avx512::block::<BT, 1, 8>(alpha, a, b, beta, c, dims, (0, 0)) }
}

thread_local! {
    /// Multiply-adds done by this thread's products (the bench's count of a gradient's work).
    static MULTIPLY_ADDS: std::cell::Cell<u64> = const { std::cell::Cell::new(0) };
}

/// The multiply-adds this thread's products have done so far (rows·inner·cols per product).
pub fn multiply_adds() -> u64 {
    MULTIPLY_ADDS.with(|c| c.get())
}

/// The product, B read as stored (`bt` false) or from its transpose, on the detected path.
fn gemm_slices(alpha: f64, a: &[f64], b: &[f64], beta: f64, c: &mut [f64], dims: Dims, bt: bool) {
    MULTIPLY_ADDS.with(|n| n.set(n.get() + (dims.0 * dims.1 * dims.2) as u64));
    if bt {
        // SAFETY: the detected path is one this CPU supports.
        unsafe { gemm_on_supported::<true>(KernelPath::detected(), alpha, a, b, beta, c, dims) }
    } else {
        // SAFETY: as above.
        unsafe { gemm_on_supported::<false>(KernelPath::detected(), alpha, a, b, beta, c, dims) }
    }
}

/// The product on `path` (which the CPU must support; else the generic one runs).
#[cfg(test)]
fn gemm_on<const BT: bool>(path: KernelPath, alpha: f64, a: &[f64], b: &[f64], beta: f64, c: &mut [f64], dims: Dims) {
    let path = if path.is_supported() { path } else { KernelPath::Generic };
    // SAFETY: the CPU supports the path (checked).
    unsafe { gemm_on_supported::<BT>(path, alpha, a, b, beta, c, dims) }
}

/// The product on `path`.
///
/// # Safety
/// The CPU must support `path`. The detected path is supported by construction, so the
/// products skip the two feature checks per call (an (8, 8) gradient makes 1,500 products).
#[inline]
unsafe fn gemm_on_supported<const BT: bool>(
    path: KernelPath,
    alpha: f64,
    a: &[f64],
    b: &[f64],
    beta: f64,
    c: &mut [f64],
    dims: Dims,
) {
    let (rows, inner, cols) = dims;
    debug_assert!(a.len() >= rows * inner && b.len() >= inner * cols && c.len() >= rows * cols);
    #[cfg(target_arch = "x86_64")]
    match path {
        // SAFETY: the caller guarantees the CPU supports the path's features.
        KernelPath::Avx512Fma if rows == 8 && cols == 8 => {
            return unsafe { gemm_avx512_8x8::<BT>(alpha, a, b, beta, c, dims) }
        }
        // SAFETY: as above.
        KernelPath::Avx512Fma => return unsafe { gemm_avx512::<BT>(alpha, a, b, beta, c, dims) },
        // SAFETY: as above.
        KernelPath::Avx2Fma => return unsafe { gemm_avx2::<BT>(alpha, a, b, beta, c, dims) },
        KernelPath::Generic => {}
    }
    let _ = path;
    gemm_portable::<BT>(alpha, a, b, beta, c, dims)
}

/// The portable product, kept out of line so the dispatch above stays a few instructions
/// (inlined, its stack frame made every small product pay for it).
#[inline(never)]
fn gemm_portable<const BT: bool>(alpha: f64, a: &[f64], b: &[f64], beta: f64, c: &mut [f64], dims: Dims) {
    gemm_body::<false, BT, 8, 4, PORTABLE>(alpha, a, b, beta, c, dims)
}

thread_local! {
    /// Reused space for transposed operands, so no product allocates after warm-up.
    static TRANSPOSED: RefCell<Vec<f64>> = const { RefCell::new(Vec::new()) };
}

/// Runs `f` on a row-major copy of `m` (Aᵀ·B reads A's transpose; B's is read in place).
fn with_transpose<R>(m: Operand<'_>, f: impl FnOnce(&[f64]) -> R) -> R {
    let (data, rows, cols) = m;
    TRANSPOSED.with(|cell| {
        let mut t = cell.borrow_mut();
        t.resize(rows * cols, 0.0);
        for j in 0..cols {
            for i in 0..rows {
                t[i * cols + j] = data[j * rows + i];
            }
        }
        f(&t)
    })
}

/// Which operand is read transposed.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Layout {
    /// A·B.
    NN,
    /// Aᵀ·B.
    TN,
    /// A·Bᵀ.
    NT,
}

fn product<SA, SB, SC>(
    layout: Layout,
    alpha: f64,
    a: &Matrix<f64, Dyn, Dyn, SA>,
    b: &Matrix<f64, Dyn, Dyn, SB>,
    beta: f64,
    c: &mut Matrix<f64, Dyn, Dyn, SC>,
) where
    SA: nalgebra::Storage<f64, Dyn, Dyn>,
    SB: nalgebra::Storage<f64, Dyn, Dyn>,
    SC: nalgebra::StorageMut<f64, Dyn, Dyn>,
{
    let (rows, inner_a) = if layout == Layout::TN { (a.ncols(), a.nrows()) } else { a.shape() };
    let (inner_b, cols) = if layout == Layout::NT { (b.ncols(), b.nrows()) } else { b.shape() };
    assert_eq!(inner_a, inner_b, "inner dimensions of the product");
    assert_eq!((rows, cols), c.shape(), "output shape of the product");
    if let (Some(am), Some(bm)) = (contiguous(a), contiguous(b)) {
        if let Some((cd, _, _)) = contiguous_mut(c) {
            let dims = (rows, inner_a, cols);
            return match layout {
                Layout::NN => gemm_slices(alpha, am.0, bm.0, beta, cd, dims, false),
                Layout::TN => with_transpose(am, |at| gemm_slices(alpha, at, bm.0, beta, cd, dims, false)),
                Layout::NT => gemm_slices(alpha, am.0, bm.0, beta, cd, dims, true),
            };
        }
    }
    match layout {
        Layout::NN => c.gemm(alpha, a, b, beta),
        Layout::TN => c.gemm_tr(alpha, a, b, beta),
        Layout::NT => c.gemm(alpha, a, &b.transpose(), beta),
    }
}

macro_rules! product_fn {
    ($(#[$doc:meta])* $name:ident, $layout:expr) => {
        $(#[$doc])*
        pub fn $name<SA, SB, SC>(
            alpha: f64,
            a: &Matrix<f64, Dyn, Dyn, SA>,
            b: &Matrix<f64, Dyn, Dyn, SB>,
            beta: f64,
            c: &mut Matrix<f64, Dyn, Dyn, SC>,
        ) where
            SA: nalgebra::Storage<f64, Dyn, Dyn>,
            SB: nalgebra::Storage<f64, Dyn, Dyn>,
            SC: nalgebra::StorageMut<f64, Dyn, Dyn>,
        {
            product($layout, alpha, a, b, beta, c)
        }
    };
}

product_fn!(
    /// C = α·A·B + β·C.
    gemm,
    Layout::NN
);
product_fn!(
    /// C = α·Aᵀ·B + β·C.
    gemm_tn,
    Layout::TN
);
product_fn!(
    /// C = α·A·Bᵀ + β·C.
    gemm_nt,
    Layout::NT
);

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DMatrix;

    fn sample(rows: usize, cols: usize, seed: usize) -> DMatrix<f64> {
        DMatrix::from_fn(rows, cols, |i, j| (((i * 31 + j * 17 + seed * 7) % 23) as f64 - 11.0) / 7.0)
    }

    #[test]
    fn kernels_match_nalgebra_for_every_block_remainder() {
        for &(rows, inner, cols) in
            &[(64, 64, 8), (8, 64, 8), (9, 5, 7), (1, 1, 1), (17, 3, 5), (3, 17, 2), (40, 7, 9), (24, 9, 13)]
        {
            let a = sample(rows, inner, 1);
            let b = sample(inner, cols, 2);
            let c0 = sample(rows, cols, 3);
            let mut c = c0.clone();
            gemm(0.7, &a, &b, -0.3, &mut c);
            assert!((&c - (&a * &b * 0.7 + &c0 * -0.3)).amax() < 1e-12);
            let at = a.transpose();
            let mut c = c0.clone();
            gemm_tn(1.5, &at, &b, 1.0, &mut c);
            assert!((&c - (&a * &b * 1.5 + &c0)).amax() < 1e-12);
            let bt = b.transpose();
            let mut c = c0.clone();
            gemm_nt(-1.0, &a, &bt, 0.0, &mut c);
            assert!((&c + &a * &b).amax() < 1e-12);
        }
    }

    /// Every path this build contains against the generic one, on every block remainder; a
    /// path this CPU lacks cannot run here and is named in the output.
    #[test]
    fn every_kernel_path_the_cpu_supports_matches_the_generic_one_and_the_fma_paths_agree_bit_for_bit() {
        let mut ran = Vec::new();
        for &path in KernelPath::compiled() {
            if !path.is_supported() {
                println!("kernel path {} not supported by this CPU: not checked", path.name());
                continue;
            }
            ran.push(path.name());
            for &(rows, inner, cols) in &[
                (64, 64, 8),
                (8, 64, 8),
                (9, 5, 7),
                (1, 1, 1),
                (17, 3, 5),
                (33, 17, 6),
                (40, 7, 9),
                (24, 9, 13),
                (56, 5, 4),
                (15, 6, 12),
                (32, 11, 8),
                (48, 3, 17),
            ] {
                let (a, b, c0) = (sample(rows, inner, 1), sample(inner, cols, 2), sample(rows, cols, 3));
                let bt = b.transpose();
                let dims = (rows, inner, cols);
                for (bd, transposed) in [(b.as_slice(), false), (bt.as_slice(), true)] {
                    let (mut generic, mut ours) = (c0.clone(), c0.clone());
                    let run = |p: KernelPath, c: &mut DMatrix<f64>| {
                        let out = c.as_mut_slice();
                        if transposed {
                            gemm_on::<true>(p, 0.7, a.as_slice(), bd, -0.3, out, dims)
                        } else {
                            gemm_on::<false>(p, 0.7, a.as_slice(), bd, -0.3, out, dims)
                        }
                    };
                    run(KernelPath::Generic, &mut generic);
                    run(path, &mut ours);
                    // FMA rounds once where the generic path rounds twice.
                    let gap = (&ours - &generic).amax();
                    assert!(gap <= 1e-13 * inner as f64, "{} at {rows}×{inner}×{cols}, bt {transposed}", path.name());
                    // The FMA paths sum each entry in the same order, so results do not depend
                    // on which of them a machine has.
                    if path != KernelPath::Generic && KernelPath::Avx2Fma.is_supported() {
                        let mut avx2 = c0.clone();
                        run(KernelPath::Avx2Fma, &mut avx2);
                        assert_eq!(ours, avx2, "{} against avx2+fma at {rows}×{inner}×{cols}", path.name());
                    }
                }
            }
        }
        assert!(ran.contains(&KernelPath::detected().name()), "the detected path is checked");
        println!("kernel paths checked against the generic one: {ran:?}");
    }

    #[test]
    fn beta_zero_ignores_garbage_in_the_output() {
        let a = sample(8, 4, 1);
        let b = sample(4, 4, 2);
        let mut c = DMatrix::from_element(8, 4, f64::NAN);
        gemm(1.0, &a, &b, 0.0, &mut c);
        assert!(c.iter().all(|v| v.is_finite()));
        for inner in [4, 40] {
            let (at, b) = (sample(inner, 8, 1), sample(inner, 4, 2));
            let mut c = DMatrix::from_element(8, 4, f64::NAN);
            gemm_tn(1.0, &at, &b, 0.0, &mut c);
            assert!(c.iter().all(|v| v.is_finite()), "tn, inner {inner}");
            let (a, bt) = (sample(8, inner, 1), sample(4, inner, 2));
            let mut c = DMatrix::from_element(8, 4, f64::NAN);
            gemm_nt(1.0, &a, &bt, 0.0, &mut c);
            assert!(c.iter().all(|v| v.is_finite()), "nt, inner {inner}");
        }
    }
}
