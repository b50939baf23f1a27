//! IEEE 754 binary16, the `float16` of DSDL, to and from `f32`.
//!
//! Written here rather than taken from the `half` crate because it is forty lines and the only
//! half-precision arithmetic we need. Rounding is to nearest, ties to even (IEEE 754); libuavcan
//! and pydronecan round ties away from zero, so a value exactly halfway between two binary16
//! numbers may encode one unit in the last place apart from theirs, and decodes the same.

/// Largest finite binary16 value.
pub const F16_MAX: f32 = 65504.0;

/// Converts to binary16 bits, rounding to nearest even; overflow gives infinity, NaN stays NaN.
pub fn f16_bits_from_f32(x: f32) -> u16 {
    let bits = x.to_bits();
    let sign = ((bits >> 16) & 0x8000) as u16;
    let exp = ((bits >> 23) & 0xFF) as i32;
    let man = bits & 0x007F_FFFF;
    if exp == 0xFF {
        // Infinity keeps a zero mantissa; any NaN becomes the quiet NaN.
        return sign | 0x7C00 | if man != 0 { 0x0200 } else { 0 };
    }
    // Re-bias the exponent from 127 to 15.
    let e = exp - 127 + 15;
    if e >= 0x1F {
        return sign | 0x7C00;
    }
    if e <= 0 {
        // A binary16 subnormal (n × 2^-24) or zero.
        if e < -10 {
            return sign;
        }
        let m = man | 0x0080_0000;
        let shift = (14 - e) as u32;
        let mut n = m >> shift;
        let rem = m & ((1 << shift) - 1);
        let half = 1 << (shift - 1);
        if rem > half || (rem == half && n & 1 == 1) {
            // May carry into the smallest normal, whose bit pattern follows on naturally.
            n += 1;
        }
        return sign | n as u16;
    }
    let mut n = ((e as u32) << 10) | (man >> 13);
    let rem = man & 0x1FFF;
    if rem > 0x1000 || (rem == 0x1000 && n & 1 == 1) {
        // A carry into the exponent is right, up to and including infinity.
        n += 1;
    }
    sign | n as u16
}

/// Converts binary16 bits to `f32` exactly.
pub fn f32_from_f16_bits(h: u16) -> f32 {
    let sign = u32::from(h & 0x8000) << 16;
    let exp = u32::from((h >> 10) & 0x1F);
    let man = u32::from(h & 0x03FF);
    let bits = match exp {
        0 => {
            // Zero or subnormal: man × 2^-24, exact in f32.
            let magnitude = man as f32 * (1.0 / 16_777_216.0);
            return if sign != 0 { -magnitude } else { magnitude };
        }
        0x1F => sign | 0x7F80_0000 | (man << 13),
        _ => sign | ((exp + 127 - 15) << 23) | (man << 13),
    };
    f32::from_bits(bits)
}

/// DSDL's saturated cast for `float16` fields: finite values clamp to ±65504, infinities and NaN
/// pass (NaN means "unknown" in BatteryInfo).
pub fn saturate_f16(x: f32) -> f32 {
    if x.is_finite() {
        x.clamp(-F16_MAX, F16_MAX)
    } else {
        x
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_non_nan_binary16_survives_a_round_trip_through_f32() {
        for h in 0..=u16::MAX {
            let f = f32_from_f16_bits(h);
            if f.is_nan() {
                assert!(f32_from_f16_bits(f16_bits_from_f32(f)).is_nan());
                continue;
            }
            assert_eq!(f16_bits_from_f32(f), h, "bits {h:#06x} -> {f}");
        }
    }

    #[test]
    fn well_known_values_have_their_textbook_bit_patterns() {
        assert_eq!(f16_bits_from_f32(1.0), 0x3C00);
        assert_eq!(f16_bits_from_f32(-2.0), 0xC000);
        assert_eq!(f16_bits_from_f32(65504.0), 0x7BFF);
        assert_eq!(f16_bits_from_f32(65520.0), 0x7C00, "rounds up to infinity");
        assert_eq!(
            f16_bits_from_f32(5.960_464_5e-8),
            0x0001,
            "smallest subnormal"
        );
        assert_eq!(
            f16_bits_from_f32(1.0 + 1.0 / 2048.0),
            0x3C00,
            "tie goes to even"
        );
        assert_eq!(
            f16_bits_from_f32(1.0 + 3.0 / 2048.0),
            0x3C02,
            "tie goes to even"
        );
    }
}
