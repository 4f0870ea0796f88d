//! Floor, ceiling and rounding for the renderer's inner loops, bit-identical to `f64::floor`,
//! `f64::ceil` and `f64::round` but inlined: on the baseline x86-64 target (no SSE4.1
//! `roundsd`) the std versions are calls into libm.

/// Magnitude from which every `f64` is an integer (2^52).
const ALL_INTEGERS: f64 = 4_503_599_627_370_496.0;

/// `x.floor()`, bit for bit (including -0.0 and infinities; NaN gives NaN).
#[inline]
pub fn floor(x: f64) -> f64 {
    if x.is_nan() || x.abs() >= ALL_INTEGERS {
        return x;
    }
    let t = x as i64 as f64;
    if t == x {
        x
    } else if t > x {
        t - 1.0
    } else {
        t
    }
}

/// `x.ceil()`, bit for bit (including -0.0 and infinities; NaN gives NaN).
#[inline]
pub fn ceil(x: f64) -> f64 {
    -floor(-x)
}

/// `x.round().clamp(0.0, 255.0) as u8`, bit for bit (NaN gives 0), without branches.
#[inline]
pub fn round_to_u8(x: f64) -> u8 {
    // Clamping before rounding gives the same byte.
    let c = x.clamp(0.0, 255.0);
    let t = c as u8;
    // The fraction `c - t` is exact; halves round away from zero.
    t + u8::from(c - t as f64 >= 0.5)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn edge_cases() -> Vec<f64> {
        let mut v = vec![
            0.0,
            -0.0,
            0.5,
            -0.5,
            0.49999999999999994,
            -0.49999999999999994,
            1.0,
            -1.0,
            1.5,
            2.5,
            254.5,
            254.49999999999997,
            255.0,
            255.5,
            256.0,
            -1e-300,
            1e-300,
            f64::MIN_POSITIVE,
            -f64::MIN_POSITIVE,
            4_503_599_627_370_495.5,
            -4_503_599_627_370_495.5,
            ALL_INTEGERS,
            -ALL_INTEGERS,
            9.3e18,
            -9.3e18,
            1e300,
            -1e300,
            f64::MAX,
            f64::MIN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
            -f64::NAN,
        ];
        for i in -300..300 {
            let x = i as f64 / 2.0;
            v.extend([x, x.next_up(), x.next_down()]);
        }
        v
    }

    fn random_values() -> impl Iterator<Item = f64> {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        (0..200_000).map(move |i| match i % 3 {
            0 => rng.random_range(-300.0..300.0),
            1 => rng.random_range(-1e6..1e6),
            _ => f64::from_bits(rng.random()),
        })
    }

    /// `ours` gives the same bits as `std` on every test value (NaN for NaN).
    fn matches_std(ours: fn(f64) -> f64, std: fn(f64) -> f64) {
        for x in edge_cases().into_iter().chain(random_values()) {
            if x.is_nan() {
                assert!(ours(x).is_nan());
            } else {
                assert_eq!(ours(x).to_bits(), std(x).to_bits(), "{x:e}");
            }
        }
    }

    #[test]
    fn floor_matches_std() {
        matches_std(floor, f64::floor);
    }

    #[test]
    fn ceil_matches_std() {
        matches_std(ceil, f64::ceil);
    }

    #[test]
    fn round_to_u8_matches_std() {
        for x in edge_cases().into_iter().chain(random_values()) {
            assert_eq!(round_to_u8(x), x.round().clamp(0.0, 255.0) as u8, "{x:e}");
        }
    }
}
