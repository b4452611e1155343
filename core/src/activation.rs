//! tanh over a slice, vectorised: the networks' activation.
//!
//! libm's tanh is scalar and calls expm1; on the swing-up's policy step (a policy and a model
//! network, batch 8, inside every ODE right-hand side) it took 61 % of the time (measured with
//! perf). This is Cephes' tanh (a rational form below 0.625, 1 − 2/(e^{2|x|} + 1) above, with
//! Cephes' Padé exp), written branch-free so the compiler vectorises it. It uses no fused
//! multiply-adds, so the AVX2 copy and the generic one give the same bits on every host.

/// |x| beyond this has tanh(x) = ±1 to the last bit (2e^{−2|x|} < 2⁻⁵⁴).
const SATURATION: f64 = 19.5;

/// Cephes tanh, |x| < 0.625: tanh x = x + x·x²·P(x²)/Q(x²).
const P: [f64; 3] = [-9.643_991_794_250_523e-1, -9.928_772_310_019_186e1, -1.614_687_684_417_084_5e3];
const Q: [f64; 3] = [1.128_116_784_916_329_3e2, 2.235_488_390_601_005_8e3, 4.844_063_053_251_255e3];

/// Cephes exp: e^r = 1 + 2r·P(r²)/(Q(r²) − r·P(r²)) for |r| ≤ ln2/2.
const EXP_P: [f64; 3] = [1.261_771_930_748_105_9e-4, 3.029_944_077_074_419_6e-2, 9.999_999_999_999_999e-1];
const EXP_Q: [f64; 4] =
    [3.001_985_051_386_644_5e-6, 2.524_483_403_496_841e-3, 2.272_655_482_081_550_3e-1, 2.000_000_000_000_000_0];
/// ln 2 split in two, so k·LN2_HI is exact for the k that occur.
const LN2_HI: f64 = 6.931_457_519_531_25e-1;
const LN2_LO: f64 = 1.428_606_820_309_417_2e-6;

/// 1.5·2⁵²: adding it rounds to an integer (ties to even) and leaves that integer in the low
/// mantissa bits, which vectorises where an f64 → i64 conversion does not (AVX2).
const ROUNDING: f64 = 6_755_399_441_055_744.0;

/// e^y for y in [−2·SATURATION, 0] as a fraction: (numerator, denominator), so the caller
/// divides once.
#[inline(always)]
fn exp_nonpositive(y: f64) -> (f64, f64) {
    let shifted = y * std::f64::consts::LOG2_E + ROUNDING;
    let k = shifted - ROUNDING;
    let r = y - k * LN2_HI - k * LN2_LO;
    let rr = r * r;
    let p = r * ((EXP_P[0] * rr + EXP_P[1]) * rr + EXP_P[2]);
    let q = ((EXP_Q[0] * rr + EXP_Q[1]) * rr + EXP_Q[2]) * rr + EXP_Q[3];
    // 2^k from its exponent bits: k + 1023 ∈ [966, 1023] is the low 12 bits of the shifted
    // value's bits plus 1023, moved to the exponent field (the shift drops the rest).
    let two_k = f64::from_bits(shifted.to_bits().wrapping_add(1023) << 52);
    // e^r = (q + p)/(q − p).
    (two_k * (q + p), q - p)
}

/// tanh of one value (the same arithmetic as [`tanh_in_place`]).
#[inline(always)]
pub fn tanh(x: f64) -> f64 {
    // Not f64::min, which would turn NaN into SATURATION: NaN passes through.
    let a = x.abs();
    let a = if a > SATURATION { SATURATION } else { a };
    let z = a * a;
    // Both branches as fractions, one division: below 0.625 a·(Q + zP)/Q, above
    // (1 − s)/(1 + s) with s = e^{−2a} = num/den.
    let p = (P[0] * z + P[1]) * z + P[2];
    let q = ((z + Q[0]) * z + Q[1]) * z + Q[2];
    let (num, den) = exp_nonpositive(-2.0 * a);
    let small = a < 0.625;
    let top = if small { a * q + a * z * p } else { den - num };
    let bottom = if small { q } else { den + num };
    (top / bottom).copysign(x)
}

#[inline(always)]
fn tanh_generic(values: &mut [f64]) {
    for v in values {
        *v = tanh(*v);
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn tanh_avx2(values: &mut [f64]) {
    tanh_generic(values)
}

/// Replaces every value by its tanh.
pub fn tanh_in_place(values: &mut [f64]) {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU supports AVX2, checked at run time just above.
        return unsafe { tanh_avx2(values) };
    }
    tanh_generic(values)
}

/// Replaces every entry of `m` by its tanh (in place where its entries are contiguous).
pub fn tanh_matrix<S: nalgebra::RawStorageMut<f64, nalgebra::Dyn, nalgebra::Dyn>>(
    m: &mut nalgebra::Matrix<f64, nalgebra::Dyn, nalgebra::Dyn, S>,
) {
    match crate::kernels::contiguous_mut(m) {
        Some((values, _, _)) => tanh_in_place(values),
        None => m.iter_mut().for_each(|v| *v = tanh(*v)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Within 2 ulp of libm's tanh (relative, or absolute near 0) across the range the networks see.
    #[test]
    fn matches_libm_to_a_few_ulp() {
        let mut worst: f64 = 0.0;
        let mut x = -25.0;
        while x < 25.0 {
            let (ours, libm) = (tanh(x), x.tanh());
            worst = worst.max((ours - libm).abs() / libm.abs().max(f64::MIN_POSITIVE) / f64::EPSILON);
            x += 0.000_731;
        }
        assert!(worst <= 2.0, "worst error {worst} ulp");
        for x in [0.0, -0.0, 1e-300, -1e-12, 0.625, -0.625, 19.5, 40.0, -1e300, f64::INFINITY] {
            assert!((tanh(x) - x.tanh()).abs() <= 2.0 * f64::EPSILON * x.tanh().abs().max(1e-300), "{x}");
            assert_eq!(tanh(x).is_sign_negative(), x.tanh().is_sign_negative(), "{x}");
        }
        assert!(tanh(f64::NAN).is_nan());
    }

    /// The vectorised copy gives the scalar one's bits.
    #[test]
    fn every_path_gives_the_same_bits() {
        let values: Vec<f64> = (0..1001).map(|i| (i as f64 - 500.0) * 0.043).collect();
        let mut fast = values.clone();
        tanh_in_place(&mut fast);
        for (v, f) in values.iter().zip(&fast) {
            assert_eq!(f.to_bits(), tanh(*v).to_bits(), "{v}");
        }
    }
}
