//! The sum of squares inside the solver's error norm, in eight lanes.
//!
//! Summed in order, one entry after another, it was bound by the scalar divider (one division
//! per entry, four cycles each) and the add chain behind it: 6 % of a (64, 8) gradient on
//! AVX-512. Eight lanes divide eight entries per instruction and add in eight chains. The lanes
//! are the same on every path (lane l takes entries 8j + l; the lanes pair 0+4, 1+5, 2+6, 3+7,
//! the pairs add left to right, then the remainder in order; each entry's scale as the scalar
//! code rounds it), so AVX2 and AVX-512 machines get the same bits. Their lanes add each square
//! with one FMA; the portable path rounds it apart from its add.

/// Σ (eᵢ / (atol + rtol·max(|aᵢ|, |bᵢ|)))²: the solver's error norm before its mean and root.
pub(crate) fn scaled_squares(e: &[f64], a: &[f64], b: &[f64], rtol: f64, atol: f64) -> f64 {
    let len = e.len().min(a.len()).min(b.len());
    let (e, a, b) = (&e[..len], &a[..len], &b[..len]);
    #[cfg(target_arch = "x86_64")]
    if crate::kernels::KernelPath::avx512() {
        // SAFETY: the detected path's CPU has AVX-512F and FMA.
        return unsafe { lanes_avx512(e, a, b, rtol, atol) };
    }
    #[cfg(target_arch = "x86_64")]
    if crate::kernels::KernelPath::avx2() {
        // SAFETY: the detected path's CPU has AVX2 and FMA.
        return unsafe { lanes_avx2(e, a, b, rtol, atol) };
    }
    let mut lanes = [0.0f64; 8];
    let full = len / 8 * 8;
    for i in (0..full).step_by(8) {
        for (l, lane) in lanes.iter_mut().enumerate() {
            let r = scaled(e[i + l], a[i + l], b[i + l], rtol, atol);
            *lane += r * r;
        }
    }
    let pairs = std::array::from_fn(|k| lanes[k] + lanes[k + 4]);
    finish(pairs, &e[full..], &a[full..], &b[full..], rtol, atol)
}

/// One entry's scaled error.
#[inline(always)]
fn scaled(e: f64, a: f64, b: f64, rtol: f64, atol: f64) -> f64 {
    e / (atol + rtol * a.abs().max(b.abs()))
}

/// The lane pairs left to right, then the remainder in order.
#[inline(always)]
fn finish(pairs: [f64; 4], e: &[f64], a: &[f64], b: &[f64], rtol: f64, atol: f64) -> f64 {
    let mut sum = ((pairs[0] + pairs[1]) + pairs[2]) + pairs[3];
    for ((e, a), b) in e.iter().zip(a).zip(b) {
        let r = scaled(*e, *a, *b, rtol, atol);
        sum += r * r;
    }
    sum
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
unsafe fn lanes_avx512(e: &[f64], a: &[f64], b: &[f64], rtol: f64, atol: f64) -> f64 {
    use crate::kernels::store4;
    use std::arch::x86_64::*;
    let full = e.len() / 8 * 8;
    let (vr, va) = (_mm512_set1_pd(rtol), _mm512_set1_pd(atol));
    let mut acc = _mm512_setzero_pd();
    for i in (0..full).step_by(8) {
        // SAFETY: i + 8 <= full <= the length of all three slices.
        let (ve, vx, vy) = unsafe {
            (_mm512_loadu_pd(e.as_ptr().add(i)), _mm512_loadu_pd(a.as_ptr().add(i)), _mm512_loadu_pd(b.as_ptr().add(i)))
        };
        let scale = _mm512_add_pd(va, _mm512_mul_pd(vr, _mm512_max_pd(_mm512_abs_pd(vx), _mm512_abs_pd(vy))));
        let r = _mm512_div_pd(ve, scale);
        acc = _mm512_fmadd_pd(r, r, acc);
    }
    let pairs = _mm256_add_pd(_mm512_castpd512_pd256(acc), _mm512_extractf64x4_pd(acc, 1));
    finish(store4(pairs), &e[full..], &a[full..], &b[full..], rtol, atol)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn lanes_avx2(e: &[f64], a: &[f64], b: &[f64], rtol: f64, atol: f64) -> f64 {
    use crate::kernels::store4;
    use std::arch::x86_64::*;
    let full = e.len() / 8 * 8;
    let (vr, va) = (_mm256_set1_pd(rtol), _mm256_set1_pd(atol));
    let sign = _mm256_set1_pd(-0.0);
    let mut acc = [_mm256_setzero_pd(); 2];
    for i in (0..full).step_by(8) {
        for (half, acc) in acc.iter_mut().enumerate() {
            let at = i + 4 * half;
            // SAFETY: at + 4 <= full <= the length of all three slices.
            let (ve, vx, vy) = unsafe {
                (
                    _mm256_loadu_pd(e.as_ptr().add(at)),
                    _mm256_loadu_pd(a.as_ptr().add(at)),
                    _mm256_loadu_pd(b.as_ptr().add(at)),
                )
            };
            let magnitude = _mm256_max_pd(_mm256_andnot_pd(sign, vx), _mm256_andnot_pd(sign, vy));
            let r = _mm256_div_pd(ve, _mm256_add_pd(va, _mm256_mul_pd(vr, magnitude)));
            *acc = _mm256_fmadd_pd(r, r, *acc);
        }
    }
    finish(store4(_mm256_add_pd(acc[0], acc[1])), &e[full..], &a[full..], &b[full..], rtol, atol)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(len: usize, s: f64) -> Vec<f64> {
        (0..len).map(|i| ((i as f64 + s) * 0.37).sin() * 10f64.powi((i % 7) as i32 - 3)).collect()
    }

    /// Every path this CPU runs against the in-order sum (within rounding), and AVX2 against
    /// AVX-512 bit for bit.
    #[test]
    fn the_lanes_sum_what_the_in_order_sum_does_and_the_fma_paths_agree() {
        for len in [0, 1, 7, 8, 9, 63, 520, 1043] {
            let (e, a, b) = (sample(len, 0.0), sample(len, 1.0), sample(len, 2.0));
            let in_order: f64 = (0..len).map(|i| scaled(e[i], a[i], b[i], 1e-6, 1e-8).powi(2)).sum();
            let ours = scaled_squares(&e, &a, &b, 1e-6, 1e-8);
            assert!((ours - in_order).abs() <= 1e-14 * in_order.abs().max(1e-300), "len {len}: {ours} vs {in_order}");
            #[cfg(target_arch = "x86_64")]
            if crate::kernels::KernelPath::Avx2Fma.is_supported()
                && crate::kernels::KernelPath::Avx512Fma.is_supported()
            {
                // SAFETY: the CPU supports both (checked).
                let (two, five) = unsafe { (lanes_avx2(&e, &a, &b, 1e-6, 1e-8), lanes_avx512(&e, &a, &b, 1e-6, 1e-8)) };
                assert_eq!(two.to_bits(), five.to_bits(), "len {len}");
            }
        }
    }
}
