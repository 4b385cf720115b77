//! `exp` for non-positive arguments in plain IEEE arithmetic: branch-free (vectorisable),
//! about 2× faster than libm in the validity loops, and bit-identical on every platform
//! (no libm differences, Rust does not contract to FMA).

const LOG2E: f64 = std::f64::consts::LOG2_E;
const LN2_HI: f64 = 6.931_471_803_691_238e-1;
const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
/// 1.5·2⁵²: adding it rounds to an integer held in the low mantissa bits.
const SHIFTER: f64 = 6_755_399_441_055_744.0;

/// `e^x` for `x ≤ 0` (relative error ≲ 3e-16); arguments below −708 give ≈ e^−708, not 0,
/// which is harmless for normalised validities because the largest term is always e^0 = 1.
#[inline(always)]
pub(crate) fn exp_nonpos(x: f64) -> f64 {
    // A select, not `max`, so that NaN propagates instead of becoming e^−708.
    let x = if x < -708.0 { -708.0 } else { x };
    let t = x * LOG2E + SHIFTER;
    let n = t - SHIFTER;
    let ni = t.to_bits().wrapping_sub(SHIFTER.to_bits()) as i64;
    let r = (x - n * LN2_HI) - n * LN2_LO;
    // Taylor polynomial of degree 12 on |r| ≤ ln2/2 (truncation < 2e-16).
    let mut p = 1.0 / 479_001_600.0;
    p = p * r + 1.0 / 39_916_800.0;
    p = p * r + 1.0 / 3_628_800.0;
    p = p * r + 1.0 / 362_880.0;
    p = p * r + 1.0 / 40_320.0;
    p = p * r + 1.0 / 5_040.0;
    p = p * r + 1.0 / 720.0;
    p = p * r + 1.0 / 120.0;
    p = p * r + 1.0 / 24.0;
    p = p * r + 1.0 / 6.0;
    p = p * r + 0.5;
    p = p * r + 1.0;
    p = p * r + 1.0;
    let scale = f64::from_bits(((ni + 1023) as u64) << 52);
    p * scale
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_libm_to_a_few_ulp() {
        let mut worst: f64 = 0.0;
        let mut x = 0.0;
        while x > -700.0 {
            let (a, b) = (exp_nonpos(x), x.exp());
            worst = worst.max(((a - b) / b).abs());
            x -= 0.001_37;
        }
        assert!(worst < 5e-16, "worst relative error {worst:e}");
        assert_eq!(exp_nonpos(0.0), 1.0);
        assert!(exp_nonpos(-1e6) > 0.0 && exp_nonpos(-1e6) < 1e-300);
        assert!(exp_nonpos(f64::NEG_INFINITY) < 1e-300);
        assert!(exp_nonpos(f64::NAN).is_nan());
    }
}
