//! Causal 4th-order Butterworth low-pass filter: two cascaded biquads.
//!
//! The analogue 4th-order Butterworth prototype factors into two 2nd-order sections with
//! quality factors `Q = 1 / (2 cos(π/8)) ≈ 0.5412` and `Q = 1 / (2 cos(3π/8)) ≈ 1.3066`. Each
//! section is discretised by the bilinear transform pre-warped at the cut-off (the RBJ cookbook
//! low-pass of the `biquad` crate), so the cascade is the exact bilinear 4th-order Butterworth:
//! gain 1 at DC, −3.01 dB at the cut-off, |H(f)|² = 1 / (1 + (tan(πf/fs) / tan(πfc/fs))⁸).
//! Direct form II transposed; causal, one sample in, one out, no allocation.

use biquad::{Biquad, Coefficients, DirectForm2Transposed, ToHertz, Type};

use crate::{Error, Result};

/// Quality factors of the two sections of a 4th-order Butterworth low-pass.
const BUTTERWORTH4_Q: [f64; 2] = [0.541_196_100_146_197, 1.306_562_964_876_376_5];

/// A causal 4th-order Butterworth low-pass filter.
#[derive(Debug, Clone, Copy)]
pub struct Butterworth4 {
    coefficients: [Coefficients<f64>; 2],
    sections: [DirectForm2Transposed<f64>; 2],
}

impl Butterworth4 {
    /// A low-pass with cut-off `cutoff_hz` for samples at `rate_hz`.
    ///
    /// # Errors
    /// [`Error::Config`] when the cut-off is not in (0, rate/2).
    pub fn new(cutoff_hz: f64, rate_hz: f64) -> Result<Self> {
        if !(cutoff_hz > 0.0 && cutoff_hz < rate_hz / 2.0) {
            return Err(Error::Config(format!(
                "low-pass cut-off {cutoff_hz} Hz must be in (0, {} Hz) at {rate_hz} Hz",
                rate_hz / 2.0
            )));
        }
        let section = |q: f64| {
            Coefficients::<f64>::from_params(Type::LowPass, rate_hz.hz(), cutoff_hz.hz(), q)
                .map_err(|e| Error::Config(format!("low-pass design failed: {e:?}")))
        };
        let coefficients = [section(BUTTERWORTH4_Q[0])?, section(BUTTERWORTH4_Q[1])?];
        Ok(Self {
            coefficients,
            sections: coefficients.map(DirectForm2Transposed::<f64>::new),
        })
    }

    /// Sets the internal state to the steady state for a constant input `x`, so that the
    /// filter starts without a transient (each section has unit DC gain).
    pub fn settle_at(&mut self, x: f64) {
        for (s, c) in self.sections.iter_mut().zip(&self.coefficients) {
            s.s1 = x * (1.0 - c.b0);
            s.s2 = x * (c.b2 - c.a2);
        }
    }

    /// Group delay of the filter at DC, in samples: for each section
    /// `H(z) = B(z⁻¹) / A(z⁻¹)`, `τ(0) = Σ n·b_n / Σ b_n − Σ n·a_n / Σ a_n` (with `a_0 = 1`).
    /// Low-frequency content such as the gait fundamental is delayed by about this much
    /// (0.139 s for 3 Hz: the analogue value is 2.613 / (2π f_c)).
    pub fn dc_group_delay_samples(&self) -> f64 {
        self.coefficients
            .iter()
            .map(|c| {
                let numerator = (c.b1 + 2.0 * c.b2) / (c.b0 + c.b1 + c.b2);
                let denominator = (c.a1 + 2.0 * c.a2) / (1.0 + c.a1 + c.a2);
                numerator - denominator
            })
            .sum()
    }

    /// Filters one sample.
    #[inline]
    pub fn process(&mut self, x: f64) -> f64 {
        let y = self.sections[0].run(x);
        self.sections[1].run(y)
    }
}

#[allow(clippy::unwrap_used)] // tests fail loudly on purpose
#[cfg(test)]
mod tests {
    use super::*;

    const RATE: f64 = 100.0;
    const CUTOFF: f64 = 3.0;

    /// Gain in dB of the filter on a sinusoid at `f` Hz, measured on the output after the
    /// transient has died out.
    fn measured_gain_db(f: f64) -> f64 {
        let mut lp = Butterworth4::new(CUTOFF, RATE).unwrap();
        let n = (60.0 * RATE) as usize;
        let mut peak: f64 = 0.0;
        for i in 0..n {
            let t = i as f64 / RATE;
            let y = lp.process((2.0 * std::f64::consts::PI * f * t).sin());
            if t > 30.0 {
                peak = peak.max(y.abs());
            }
        }
        20.0 * peak.log10()
    }

    #[test]
    fn unit_gain_at_dc() {
        let mut lp = Butterworth4::new(CUTOFF, RATE).unwrap();
        let mut y = 0.0;
        for _ in 0..2000 {
            y = lp.process(9.81);
        }
        assert!((y - 9.81).abs() < 1e-9, "{y}");
    }

    #[test]
    fn minus_3_db_at_cutoff() {
        let g = measured_gain_db(CUTOFF);
        assert!((g + 3.01).abs() < 0.05, "{g} dB");
    }

    #[test]
    fn minus_24_db_at_twice_cutoff() {
        // Analogue Butterworth: -10 log10(1 + 2^8) = -24.1 dB; the bilinear warping at
        // 6 Hz / 100 Hz makes it -24.4 dB.
        let g = measured_gain_db(2.0 * CUTOFF);
        assert!((g + 24.4).abs() < 0.2, "{g} dB");
    }

    #[test]
    fn passband_is_flat_below_cutoff() {
        let g = measured_gain_db(1.0);
        assert!(g.abs() < 0.05, "{g} dB at 1 Hz");
    }

    #[test]
    fn dc_group_delay_matches_the_analogue_prototype_and_a_measured_delay() {
        let lp = Butterworth4::new(CUTOFF, RATE).unwrap();
        let tau = lp.dc_group_delay_samples() / RATE;
        // Analogue 4th-order Butterworth: τ(0) = (1/ω_c) Σ_k 1 / sin((2k − 1)π / 8), k = 1..4,
        // halved over conjugate pairs: 2.6131 / ω_c.
        let analogue = 2.613_125_929_752_753 / (2.0 * std::f64::consts::PI * CUTOFF);
        assert!(
            (tau - analogue).abs() < 0.02 * analogue,
            "{tau} vs {analogue}"
        );
        // A slow Gaussian bump comes out delayed by about τ.
        let mut lp = Butterworth4::new(CUTOFF, RATE).unwrap();
        let (mut best_t, mut best) = (0.0, f64::MIN);
        for i in 0..1000 {
            let t = i as f64 / RATE;
            let y = lp.process((-((t - 5.0) / 0.5).powi(2)).exp());
            if y > best {
                (best_t, best) = (t, y);
            }
        }
        assert!(
            (best_t - 5.0 - tau).abs() < 0.015,
            "peak delayed by {}",
            best_t - 5.0
        );
    }

    #[test]
    fn settled_filter_has_no_transient() {
        let mut lp = Butterworth4::new(CUTOFF, RATE).unwrap();
        lp.settle_at(9.81);
        for _ in 0..100 {
            assert!((lp.process(9.81) - 9.81).abs() < 1e-9);
        }
    }

    #[test]
    fn rejects_cutoff_above_nyquist() {
        assert!(Butterworth4::new(60.0, RATE).is_err());
        assert!(Butterworth4::new(0.0, RATE).is_err());
    }
}
