//! Little-endian blob packing for the store, and IEEE half-float conversion.

/// Packs `f32`s.
pub(crate) fn from_f32(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// Packs `f64`s.
pub(crate) fn from_f64(v: &[f64]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// Packs `u32`s.
pub(crate) fn from_u32(v: &[u32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// Packs `f32`s as half floats.
pub(crate) fn from_f32_as_f16(v: &[f32]) -> Vec<u8> {
    v.iter()
        .flat_map(|&x| f32_to_f16(x).to_le_bytes())
        .collect()
}

/// Unpacks `f32`s; `None` when the length is not a multiple of 4.
pub(crate) fn to_f32(b: &[u8]) -> Option<Vec<f32>> {
    b.len().is_multiple_of(4).then(|| {
        b.chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect()
    })
}

/// Unpacks `f64`s; `None` when the length is not a multiple of 8.
pub(crate) fn to_f64(b: &[u8]) -> Option<Vec<f64>> {
    b.len().is_multiple_of(8).then(|| {
        b.chunks_exact(8)
            .map(|c| f64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]))
            .collect()
    })
}

/// Unpacks `u32`s; `None` when the length is not a multiple of 4.
pub(crate) fn to_u32(b: &[u8]) -> Option<Vec<u32>> {
    b.len().is_multiple_of(4).then(|| {
        b.chunks_exact(4)
            .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect()
    })
}

/// Unpacks half floats to `f32`; `None` when the length is odd.
pub(crate) fn f16_to_f32_vec(b: &[u8]) -> Option<Vec<f32>> {
    b.len().is_multiple_of(2).then(|| {
        b.chunks_exact(2)
            .map(|c| f16_to_f32(u16::from_le_bytes([c[0], c[1]])))
            .collect()
    })
}

/// Converts an `f32` to IEEE 754 binary16 bits, rounding to nearest even; overflow gives
/// infinity, NaN stays NaN.
pub fn f32_to_f16(x: f32) -> u16 {
    let bits = x.to_bits();
    let sign = ((bits >> 16) & 0x8000) as u16;
    let exp = ((bits >> 23) & 0xff) as i32;
    let man = bits & 0x007f_ffff;
    if exp == 0xff {
        // Inf or NaN.
        return sign | 0x7c00 | if man != 0 { 0x200 } else { 0 };
    }
    let e = exp - 127 + 15;
    if e >= 0x1f {
        return sign | 0x7c00;
    }
    if e <= 0 {
        // Subnormal half (or zero).
        if e < -10 {
            return sign;
        }
        let m = man | 0x0080_0000;
        let shift = (14 - e) as u32;
        let half = m >> shift;
        let rem = m & ((1 << shift) - 1);
        let mid = 1 << (shift - 1);
        let round = u32::from(rem > mid || (rem == mid && (half & 1) == 1));
        return sign | (half + round) as u16;
    }
    let half = ((e as u32) << 10) | (man >> 13);
    let rem = man & 0x1fff;
    let round = u32::from(rem > 0x1000 || (rem == 0x1000 && (half & 1) == 1));
    // A carry out of the mantissa correctly increments the exponent (up to infinity).
    sign | (half + round) as u16
}

/// Converts IEEE 754 binary16 bits to `f32` (exact).
pub fn f16_to_f32(h: u16) -> f32 {
    let sign = u32::from(h & 0x8000) << 16;
    let exp = u32::from((h >> 10) & 0x1f);
    let man = u32::from(h & 0x3ff);
    let bits = if exp == 0 {
        if man == 0 {
            sign
        } else {
            // Subnormal: normalise.
            let mut e = 127 - 15 + 1;
            let mut m = man;
            while m & 0x400 == 0 {
                m <<= 1;
                e -= 1;
            }
            sign | ((e as u32) << 23) | ((m & 0x3ff) << 13)
        }
    } else if exp == 0x1f {
        sign | 0x7f80_0000 | (man << 13)
    } else {
        sign | ((exp + 127 - 15) << 23) | (man << 13)
    };
    f32::from_bits(bits)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn half_floats_round_trip_known_values() {
        for (x, h) in [
            (0.0f32, 0x0000u16),
            (1.0, 0x3c00),
            (-2.0, 0xc000),
            (0.5, 0x3800),
            (65504.0, 0x7bff),
            (6.1035156e-5, 0x0400),
            (5.9604645e-8, 0x0001),
        ] {
            assert_eq!(f32_to_f16(x), h, "{x}");
            assert_eq!(f16_to_f32(h), x, "{h:#x}");
        }
        assert_eq!(f32_to_f16(1e6), 0x7c00);
        assert!(f16_to_f32(f32_to_f16(f32::NAN)).is_nan());
    }

    #[test]
    fn half_float_error_is_small_on_unit_range() {
        let mut worst = 0.0f32;
        for i in 0..20000 {
            let x = -1.0 + i as f32 / 10000.0;
            let y = f16_to_f32(f32_to_f16(x));
            worst = worst.max((x - y).abs());
        }
        assert!(worst <= 1.0 / 2048.0 + 1e-7, "{worst}");
    }

    #[test]
    fn blobs_reject_ragged_lengths() {
        assert!(to_f32(&[0, 1, 2]).is_none());
        assert!(to_f64(&[0; 9]).is_none());
        assert!(f16_to_f32_vec(&[0; 3]).is_none());
        assert_eq!(to_u32(&from_u32(&[7, 9])), Some(vec![7, 9]));
        assert_eq!(to_f64(&from_f64(&[1.5])), Some(vec![1.5]));
        assert_eq!(to_f32(&from_f32(&[2.5])), Some(vec![2.5]));
        assert_eq!(f16_to_f32_vec(&from_f32_as_f16(&[0.25])), Some(vec![0.25]));
    }
}
