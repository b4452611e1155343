//! Linear combinations of stage vectors, the solver's only vector work besides the right-hand side.

/// acc + c·x, fused (one rounding) on the FMA paths, as two roundings on the portable one.
#[inline(always)]
fn madd<const FMA: bool>(c: f64, x: f64, acc: f64) -> f64 {
    if FMA {
        c.mul_add(x, acc)
    } else {
        acc + c * x
    }
}

/// y += a·x, rounded as [`combine`] rounds on this CPU's path.
pub(crate) fn axpy(a: f64, x: &[f64], y: &mut [f64]) {
    #[cfg(target_arch = "x86_64")]
    if crate::kernels::KernelPath::avx2() {
        // SAFETY: the detected path's CPU has AVX2 and FMA.
        return unsafe { axpy_fma(a, x, y) };
    }
    axpy_any::<false>(a, x, y)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn axpy_fma(a: f64, x: &[f64], y: &mut [f64]) {
    axpy_any::<true>(a, x, y)
}

#[inline(always)]
fn axpy_any<const FMA: bool>(a: f64, x: &[f64], y: &mut [f64]) {
    for (yi, xi) in y.iter_mut().zip(x) {
        *yi = madd::<FMA>(a, *xi, *yi);
    }
}

/// out = base + Σ c·x over `terms` (base zero when `None`), in one pass over memory.
///
/// Each entry is summed in the terms' order, as the same axpys one after another would (so the
/// result is bit-identical to them); a Dopri5 stage has up to six terms, and six passes over a
/// 1,000-entry adjoint state cost more than its arithmetic. On the AVX2 and AVX-512 paths each
/// term is one FMA: half the arithmetic of a multiply and an add (the sums were bound by it),
/// one rounding instead of two, and the same bits on either path.
pub(crate) fn combine(out: &mut [f64], base: Option<&[f64]>, terms: &[(f64, &[f64])]) {
    #[cfg(target_arch = "x86_64")]
    if crate::kernels::KernelPath::avx512() {
        // SAFETY: the detected path's CPU has AVX-512F and FMA.
        return unsafe { combine_avx512(out, base, terms) };
    }
    #[cfg(target_arch = "x86_64")]
    if crate::kernels::KernelPath::avx2() {
        // SAFETY: the detected path's CPU has AVX2 and FMA.
        return unsafe { combine_avx2(out, base, terms) };
    }
    combine_any::<false>(out, base, terms)
}

/// [`combine_any`] compiled for AVX-512: eight lanes a vector. Slower than AVX2 where the
/// vectors straddle cache lines (malloc's 16-byte alignment: 443 ns against 272 on a 520-entry,
/// six-term sum), faster on cache-line-aligned ones (193 against 266): the binaries' allocator
/// ([`crate::alloc`]) gives them that.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
unsafe fn combine_avx512(out: &mut [f64], base: Option<&[f64]>, terms: &[(f64, &[f64])]) {
    combine_any::<true>(out, base, terms)
}

/// [`combine_any`] compiled for AVX2 + FMA: four lanes a vector instead of SSE2's two.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn combine_avx2(out: &mut [f64], base: Option<&[f64]>, terms: &[(f64, &[f64])]) {
    combine_any::<true>(out, base, terms)
}

#[inline(always)]
fn combine_any<const FMA: bool>(out: &mut [f64], base: Option<&[f64]>, terms: &[(f64, &[f64])]) {
    // A fixed term count per copy, so each entry's sum unrolls and the loop over entries vectorises.
    match terms.len() {
        0 => combine_n::<0, FMA>(out, base, terms),
        1 => combine_n::<1, FMA>(out, base, terms),
        2 => combine_n::<2, FMA>(out, base, terms),
        3 => combine_n::<3, FMA>(out, base, terms),
        4 => combine_n::<4, FMA>(out, base, terms),
        5 => combine_n::<5, FMA>(out, base, terms),
        6 => combine_n::<6, FMA>(out, base, terms),
        _ => {
            combine_n::<6, FMA>(out, base, &terms[..6]);
            for &(c, x) in &terms[6..] {
                axpy_any::<FMA>(c, x, out);
            }
        }
    }
}

#[inline(always)]
fn combine_n<const N: usize, const FMA: bool>(out: &mut [f64], base: Option<&[f64]>, terms: &[(f64, &[f64])]) {
    let len = out.len();
    let c: [f64; N] = std::array::from_fn(|t| terms[t].0);
    let x: [&[f64]; N] = std::array::from_fn(|t| &terms[t].1[..len]);
    match base {
        Some(b) => {
            let b = &b[..len];
            for i in 0..len {
                let mut acc = b[i];
                for t in 0..N {
                    acc = madd::<FMA>(c[t], x[t][i], acc);
                }
                out[i] = acc;
            }
        }
        None => {
            for i in 0..len {
                let mut acc = 0.0;
                for t in 0..N {
                    acc = madd::<FMA>(c[t], x[t][i], acc);
                }
                out[i] = acc;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn combine_is_the_axpys_in_order_bit_for_bit() {
        for len in [0, 1, 7, 8, 9, 520, 1043] {
            let v = |s: f64| (0..len).map(|i| ((i as f64 + s) * 0.37).sin() * 1e3).collect::<Vec<_>>();
            let (base, x1, x2, x3) = (v(0.0), v(1.0), v(2.0), v(3.0));
            let terms = [(0.2, &x1[..]), (-1.7e-3, &x2[..]), (9.9, &x3[..])];
            let mut expected = base.clone();
            for (c, x) in terms {
                axpy(c, x, &mut expected);
            }
            let mut out = vec![f64::NAN; len];
            combine(&mut out, Some(&base), &terms);
            assert_eq!(out, expected, "len {len}");
            let mut from_zero = vec![0.0; len];
            for (c, x) in terms {
                axpy(c, x, &mut from_zero);
            }
            combine(&mut out, None, &terms);
            assert_eq!(out, from_zero, "len {len}, no base");
        }
    }

    /// Each FMA path is the chain of fused multiply-adds in the terms' order, entry by entry, so
    /// AVX2 and AVX-512 machines compute the same solves.
    #[test]
    fn the_fma_paths_are_one_fused_chain_per_entry() {
        let len = 1043;
        let v = |s: f64| (0..len).map(|i| ((i as f64 + s) * 0.37).sin() * 1e3).collect::<Vec<_>>();
        let xs: Vec<Vec<f64>> = (1..=6).map(|s| v(s as f64)).collect();
        let base = v(0.0);
        let terms: Vec<(f64, &[f64])> =
            xs.iter().zip([0.2, -1.7e-3, 9.9, 1.0 / 3.0, -7.0, 1e-9]).map(|(x, c)| (c, &x[..])).collect();
        let fused: Vec<f64> =
            (0..len).map(|i| terms.iter().fold(base[i], |acc, (c, x)| c.mul_add(x[i], acc))).collect();
        let mut out = vec![f64::NAN; len];
        combine_any::<true>(&mut out, Some(&base), &terms);
        assert_eq!(out, fused, "portable copy with fma");
        #[cfg(target_arch = "x86_64")]
        for path in [crate::kernels::KernelPath::Avx2Fma, crate::kernels::KernelPath::Avx512Fma] {
            if !path.is_supported() {
                println!("{path:?} not supported by this CPU: not checked");
                continue;
            }
            out.fill(f64::NAN);
            // SAFETY: the CPU supports the path (checked).
            unsafe {
                match path {
                    crate::kernels::KernelPath::Avx2Fma => combine_avx2(&mut out, Some(&base), &terms),
                    _ => combine_avx512(&mut out, Some(&base), &terms),
                }
            }
            assert_eq!(out, fused, "{path:?}");
        }
    }
}
