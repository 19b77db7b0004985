//! Element-wise passes as wide as the CPU allows, and the polynomial exp they use.

/// Elements per parallel task.
pub(crate) const CHUNK: usize = 1 << 14;

/// Runs the block compiled for AVX-512 (16 lanes) or AVX2 + FMA (8) where the CPU has them,
/// else for the baseline (SSE2, 4): the binary stays portable and the element-wise passes
/// (the ELU's `exp` above all) run as wide as the machine. Each branch gets its own copy of the
/// block, called from one place, so it is inlined into the function compiled for its features.
/// Rust never contracts a multiply and an add into an FMA, so every branch gives the same bits.
macro_rules! wide {
    ($body:block) => {{
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                // SAFETY: the CPU has the features `on_avx512` is compiled for.
                unsafe { $crate::simd::on_avx512(|| $body) }
            } else if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
                // SAFETY: as above, for `on_avx2`.
                unsafe { $crate::simd::on_avx2(|| $body) }
            } else {
                $body
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            $body
        }
    }};
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
pub(crate) fn on_avx512<R>(f: impl FnOnce() -> R) -> R {
    f()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
pub(crate) fn on_avx2<R>(f: impl FnOnce() -> R) -> R {
    f()
}

/// eˣ for x ≤ 0 (clamped at −87, where it is below f32's normal range): 2ᵏ·eʳ with a
/// degree-6 polynomial on |r| ≤ ln2/2; relative error < 2e-7; branch-free so loops over it
/// vectorise.
#[inline(always)]
pub(crate) fn exp_nonpositive(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    // Adding and subtracting 1.5·2²³ rounds to the nearest integer without a rounding instruction.
    const ROUND: f32 = 12_582_912.0;
    let x = x.max(-87.0);
    let shifted = x * LOG2E + ROUND;
    let k = shifted - ROUND;
    let r = x - k * LN2_HI - k * LN2_LO;
    let p = 1.0
        + r * (1.0 + r * (0.5 + r * (1.666_666_7e-1 + r * (4.166_579_6e-2 + r * (8.333_452e-3 + r * 1.393_718_9e-3)))));
    // The integer k sits in `shifted`'s low mantissa bits (its ulp is 1), so 2ᵏ's exponent
    // field comes from integer arithmetic on the bits: `k as i32` would not vectorise (it is
    // a saturating, NaN-checking conversion, done element by element).
    let k_bits = shifted.to_bits().wrapping_sub(ROUND.to_bits());
    p * f32::from_bits(k_bits.wrapping_add(127) << 23)
}
pub(crate) use wide;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_polynomial_exp_matches_libm() {
        let mut worst = 0.0f32;
        for k in 0..=200_000 {
            let x = -87.0 * k as f32 / 200_000.0;
            let (a, b) = (exp_nonpositive(x), x.exp());
            worst = worst.max((a - b).abs() / b.max(f32::MIN_POSITIVE));
        }
        assert!(worst < 4e-7, "worst relative error {worst}");
        let tiny = exp_nonpositive(-1000.0);
        assert!(tiny.is_finite() && (0.0..1e-37).contains(&tiny), "{tiny}");
    }
}
