//! Linear combinations of stage vectors, the solver's only vector work besides the right-hand side.

/// y += a·x.
pub(crate) fn axpy(a: f64, x: &[f64], y: &mut [f64]) {
    for (yi, xi) in y.iter_mut().zip(x) {
        *yi += a * xi;
    }
}

/// out = base + Σ c·x over `terms` (base zero when `None`), in one pass over memory.
///
/// Each entry is summed in the terms' order, as the same axpys one after another would (so the
/// result is bit-identical to them); a Dopri5 stage has up to six terms, and six passes over a
/// 1,000-entry adjoint state cost more than its arithmetic.
pub(crate) fn combine(out: &mut [f64], base: Option<&[f64]>, terms: &[(f64, &[f64])]) {
    #[cfg(target_arch = "x86_64")]
    if crate::kernels::KernelPath::avx512() {
        // SAFETY: the detected path's CPU has AVX-512F.
        return unsafe { combine_avx512(out, base, terms) };
    }
    #[cfg(target_arch = "x86_64")]
    if crate::kernels::KernelPath::avx2() {
        // SAFETY: the detected path's CPU has AVX2.
        return unsafe { combine_avx2(out, base, terms) };
    }
    combine_any(out, base, terms)
}

/// [`combine_any`] compiled for AVX-512: eight lanes a vector. Slower than AVX2 where the
/// vectors straddle cache lines (malloc's 16-byte alignment: 443 ns against 272 on a 520-entry,
/// six-term sum), faster on cache-line-aligned ones (193 against 266): the binaries' allocator
/// ([`crate::alloc`]) gives them that.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2")]
unsafe fn combine_avx512(out: &mut [f64], base: Option<&[f64]>, terms: &[(f64, &[f64])]) {
    combine_any(out, base, terms)
}

/// [`combine_any`] compiled for AVX2: four lanes a vector instead of SSE2's two. Without FMA
/// contraction (Rust never contracts) every entry rounds as in the portable copy.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn combine_avx2(out: &mut [f64], base: Option<&[f64]>, terms: &[(f64, &[f64])]) {
    combine_any(out, base, terms)
}

#[inline(always)]
fn combine_any(out: &mut [f64], base: Option<&[f64]>, terms: &[(f64, &[f64])]) {
    // A fixed term count per copy, so each entry's sum unrolls and the loop over entries vectorises.
    match terms.len() {
        0 => combine_n::<0>(out, base, terms),
        1 => combine_n::<1>(out, base, terms),
        2 => combine_n::<2>(out, base, terms),
        3 => combine_n::<3>(out, base, terms),
        4 => combine_n::<4>(out, base, terms),
        5 => combine_n::<5>(out, base, terms),
        6 => combine_n::<6>(out, base, terms),
        _ => {
            combine_n::<6>(out, base, &terms[..6]);
            for &(c, x) in &terms[6..] {
                axpy(c, x, out);
            }
        }
    }
}

#[inline(always)]
fn combine_n<const N: usize>(out: &mut [f64], base: Option<&[f64]>, terms: &[(f64, &[f64])]) {
    let len = out.len();
    let c: [f64; N] = std::array::from_fn(|t| terms[t].0);
    let x: [&[f64]; N] = std::array::from_fn(|t| &terms[t].1[..len]);
    match base {
        Some(b) => {
            let b = &b[..len];
            for i in 0..len {
                let mut acc = b[i];
                for t in 0..N {
                    acc += c[t] * x[t][i];
                }
                out[i] = acc;
            }
        }
        None => {
            for i in 0..len {
                let mut acc = 0.0;
                for t in 0..N {
                    acc += c[t] * x[t][i];
                }
                out[i] = acc;
            }
        }
    }
}

/// Σ (eᵢ / (atol + rtol·max(|aᵢ|, |bᵢ|)))²: the solver's error norm before its mean and root.
///
/// Summed in order, one entry after another: partial sums in lanes would be faster but move
/// the sum by an ulp, and with it an accept-or-reject decision now and then (exp2 --quick
/// measured CE (64, 8) 4.7e-5 apart at episode 2), for no gain the bench could resolve.
pub(crate) fn scaled_squares(e: &[f64], a: &[f64], b: &[f64], rtol: f64, atol: f64) -> f64 {
    e.iter()
        .zip(a)
        .zip(b)
        .map(|((e, a), b)| {
            let r = e / (atol + rtol * a.abs().max(b.abs()));
            r * r
        })
        .sum()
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
}
