//! Exact float operations without libm calls or integer conversions, so that the row loops that use
//! them vectorise and give the same bits as a scalar ray cast: floor, truncation and rounding to a grey
//! level by the 1.5·2²³ trick.

/// 2²³: adding it to a float in [0, 2²³) rounds it to an integer (the spacing of floats there is 1).
pub(super) const TWO_23: f32 = 8_388_608.0;

/// `x.floor()` for |x| < 2²², branch-free and without integer conversions (so that loops of it
/// vectorise): (x + 1.5·2²³) − 1.5·2²³ rounds x to the nearest integer, exactly.
#[inline(always)]
pub(super) fn floor_f32(x: f32) -> f32 {
    pub(super) const MAGIC: f32 = 12_582_912.0;
    let r = (x + MAGIC) - MAGIC;
    if r > x { r - 1.0 } else { r }
}

/// `x.trunc()`, exactly, for every f32 (NaN and infinities pass through), branch-free and without
/// integer conversions: |x| rounded to an integer by adding 2²³, then corrected down.
#[inline(always)]
pub(super) fn trunc_f32(x: f32) -> f32 {
    let a = x.abs();
    let r = (a + TWO_23) - TWO_23;
    let t = if r > a { r - 1.0 } else { r };
    let t = if a >= TWO_23 { a } else { t };
    t.copysign(x)
}

/// `x.round().clamp(0.0, 255.0) as u8` (round half away from zero) without a libm call: the same value
/// for every input.
#[inline(always)]
pub(super) fn to_u8(x: f32) -> u8 {
    // NaN and anything not above 0 round to 0; x − trunc(x) is exact.
    if x.is_nan() || x <= 0.0 {
        return 0;
    }
    if x >= 255.0 {
        return 255;
    }
    let t = x as u32;
    let up = u32::from(x - t as f32 >= 0.5);
    (t + up) as u8
}

/// [`to_u8`] without branches or integer conversions, for vectorised loops: the same value for every
/// input.
#[inline(always)]
pub(super) fn to_u8_vec(x: f32) -> u8 {
    // NaN and x ≤ 0 → 0; above 255 → 255; then round half away from zero (y − floor(y) is exact);
    // an integer v in [0, 255] plus 2²³ has v in its low mantissa bits.
    let y = if x > 0.0 { x } else { 0.0 };
    let y = if y < 255.0 { y } else { 255.0 };
    let r = (y + TWO_23) - TWO_23;
    let fl = if r > y { r - 1.0 } else { r };
    let v = if y - fl >= 0.5 { fl + 1.0 } else { fl };
    (v + TWO_23).to_bits() as u8
}
