//! Smooth interpolation helpers of the synthetic walk: a C² piecewise quintic Hermite curve and
//! the quintic smootherstep.
//!
//! On a knot interval `[t_i, t_i+1]` of length h, with `u = (t − t_i)/h`, the curve is
//! `y_i H0(u) + h m_i H1(u) + h m_i+1 H4(u) + y_i+1 H5(u)` with the quintic Hermite basis
//! `H0 = 1 − 10u³ + 15u⁴ − 6u⁵`, `H1 = u − 6u³ + 8u⁴ − 3u⁵`, `H4 = −4u³ + 7u⁴ − 3u⁵`,
//! `H5 = 10u³ − 15u⁴ + 6u⁵`: values `y` and slopes `m` at the knots, zero second derivatives
//! there, so the curve is C² (continuous acceleration). Hand-written: the spline crates offer
//! cubic / Catmull-Rom curves (C¹) but not this C² Hermite form with given slopes.

/// A C² curve through knots: piecewise quintic Hermite with given slopes and zero second
/// derivatives at the knots, constant outside the knot range.
#[derive(Debug, Clone)]
pub(crate) struct C2Curve {
    t: Vec<f64>,
    y: Vec<f64>,
    m: Vec<f64>,
}

impl C2Curve {
    /// Knots `(t, y)` with slopes from central secants, zero slope at both ends.
    pub(crate) fn with_secant_slopes(t: Vec<f64>, y: Vec<f64>) -> Self {
        let n = t.len();
        let mut m = vec![0.0; n];
        for i in 1..n.saturating_sub(1) {
            m[i] = (y[i + 1] - y[i - 1]) / (t[i + 1] - t[i - 1]);
        }
        Self { t, y, m }
    }

    /// Knots `(t, y)` with zero slopes everywhere (a smoothed staircase).
    pub(crate) fn flat(t: Vec<f64>, y: Vec<f64>) -> Self {
        let m = vec![0.0; t.len()];
        Self { t, y, m }
    }

    /// Value at time `t`.
    pub(crate) fn eval(&self, t: f64) -> f64 {
        let n = self.t.len();
        if t <= self.t[0] {
            return self.y[0];
        }
        if t >= self.t[n - 1] {
            return self.y[n - 1];
        }
        let i = self.t.partition_point(|&k| k <= t) - 1;
        let h = self.t[i + 1] - self.t[i];
        let u = (t - self.t[i]) / h;
        let (u2, u3) = (u * u, u * u * u);
        let (u4, u5) = (u3 * u, u3 * u2);
        let h0 = 1.0 - 10.0 * u3 + 15.0 * u4 - 6.0 * u5;
        let h1 = u - 6.0 * u3 + 8.0 * u4 - 3.0 * u5;
        let h4 = -4.0 * u3 + 7.0 * u4 - 3.0 * u5;
        let h5 = 10.0 * u3 - 15.0 * u4 + 6.0 * u5;
        self.y[i] * h0 + h * self.m[i] * h1 + h * self.m[i + 1] * h4 + self.y[i + 1] * h5
    }
}

/// Quintic smootherstep on [0, 1] (C², 0 -> 1), clamped outside.
pub(crate) fn smootherstep(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * x * (x * (6.0 * x - 15.0) + 10.0)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests fail loudly on purpose
mod tests {
    use super::*;

    #[test]
    fn c2_curve_interpolates_knots_and_is_flat_outside() {
        let c = C2Curve::with_secant_slopes(vec![0.0, 1.0, 3.0], vec![0.0, 2.0, 3.0]);
        assert!((c.eval(1.0) - 2.0).abs() < 1e-12);
        assert!((c.eval(3.0) - 3.0).abs() < 1e-12);
        assert_eq!(c.eval(-1.0), 0.0);
        assert_eq!(c.eval(5.0), 3.0);
        // Slope at the interior knot is the central secant (3 - 0) / 3 = 1.
        let h = 1e-6;
        let slope = (c.eval(1.0 + h) - c.eval(1.0 - h)) / (2.0 * h);
        assert!((slope - 1.0).abs() < 1e-6, "{slope}");
    }

    #[test]
    fn smootherstep_is_clamped_and_symmetric() {
        assert_eq!(smootherstep(-1.0), 0.0);
        assert_eq!(smootherstep(2.0), 1.0);
        assert!((smootherstep(0.3) + smootherstep(0.7) - 1.0).abs() < 1e-12);
    }
}
