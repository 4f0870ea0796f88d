//! Robust kernels (M-estimators) applied to the norm of a factor's whitened residual.
//!
//! For a factor with whitened residual `e` (residual divided by its sigmas), the cost is
//! `rho(|e|)` instead of `|e|^2 / 2`. Every kernel is written as a loss `rho(x)` of the
//! whitened residual norm `x >= 0` and the iteratively-reweighted-least-squares weight
//! `w(x) = rho'(x) / x`, so that a Gauss-Newton step on `w * |e|^2 / 2` has the gradient of
//! the robust cost. These are the definitions of GTSAM's `noiseModel::mEstimator`:
//!
//! | kernel | `rho(x)` | `w(x)` |
//! |---|---|---|
//! | none | `x^2/2` | `1` |
//! | Tukey (paper eq. 11) | `c^2/6 (1 - (1 - (x/c)^2)^3)` for `x <= c`, else `c^2/6` | `(1 - (x/c)^2)^2`, else `0` |
//! | Huber | `x^2/2` for `x <= c`, else `c x - c^2/2` | `1`, else `c/x` |
//! | Cauchy | `c^2/2 ln(1 + (x/c)^2)` | `1 / (1 + (x/c)^2)` |
//!
//! `c` is in units of the whitened residual (sigmas). GTSAM's Tukey default is 4.685 (95%
//! efficiency on Gaussian data).

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::{Error, Result};

/// GTSAM's default Tukey constant (95% asymptotic efficiency on Gaussian noise).
pub const TUKEY_DEFAULT_C: f64 = 4.685;
/// GTSAM's default Huber constant.
pub const HUBER_DEFAULT_C: f64 = 1.345;
/// GTSAM's default Cauchy constant.
pub const CAUCHY_DEFAULT_C: f64 = 0.1;

/// The family of a robust kernel, as named in the factor log (`none|tukey|huber|cauchy`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum KernelKind {
    /// Plain least squares.
    None,
    /// Tukey's biweight (redescending: gross outliers get weight 0).
    Tukey,
    /// Huber (quadratic, then linear).
    Huber,
    /// Cauchy (Lorentzian).
    Cauchy,
}

impl fmt::Display for KernelKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            KernelKind::None => "none",
            KernelKind::Tukey => "tukey",
            KernelKind::Huber => "huber",
            KernelKind::Cauchy => "cauchy",
        })
    }
}

impl FromStr for KernelKind {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, Self::Err> {
        match s.trim() {
            "none" => Ok(KernelKind::None),
            "tukey" => Ok(KernelKind::Tukey),
            "huber" => Ok(KernelKind::Huber),
            "cauchy" => Ok(KernelKind::Cauchy),
            other => Err(format!("`{other}` is not one of none|tukey|huber|cauchy")),
        }
    }
}

/// A robust kernel with its constant `c` (whitened units; ignored for [`KernelKind::None`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Kernel {
    /// The family.
    pub kind: KernelKind,
    /// The constant on the whitened residual norm.
    pub c: f64,
}

impl Kernel {
    /// Plain least squares.
    pub const NONE: Kernel = Kernel {
        kind: KernelKind::None,
        c: 0.0,
    };

    /// A Tukey kernel with constant `c`.
    pub fn tukey(c: f64) -> Self {
        Kernel {
            kind: KernelKind::Tukey,
            c,
        }
    }

    /// Builds a kernel, checking that `c` is positive and finite for the robust families.
    ///
    /// # Errors
    /// [`Error::Config`] for a non-positive or non-finite constant.
    pub fn new(kind: KernelKind, c: f64) -> Result<Self> {
        let k = Kernel { kind, c };
        k.validate()?;
        Ok(k)
    }

    /// Checks the constant.
    ///
    /// # Errors
    /// [`Error::Config`] for a robust kernel whose `c` is not positive and finite.
    pub fn validate(&self) -> Result<()> {
        if self.kind != KernelKind::None && !(self.c.is_finite() && self.c > 0.0) {
            return Err(Error::Config(format!(
                "kernel {} needs a positive constant, got {}",
                self.kind, self.c
            )));
        }
        Ok(())
    }

    /// The loss `rho(x)` of the whitened residual norm `x`.
    pub fn loss(&self, x: f64) -> f64 {
        let x = x.abs();
        let c = self.c;
        match self.kind {
            KernelKind::None => 0.5 * x * x,
            KernelKind::Tukey => {
                let c2 = c * c / 6.0;
                if x <= c {
                    let u = 1.0 - (x / c).powi(2);
                    c2 * (1.0 - u * u * u)
                } else {
                    c2
                }
            }
            KernelKind::Huber => {
                if x <= c {
                    0.5 * x * x
                } else {
                    c * x - 0.5 * c * c
                }
            }
            KernelKind::Cauchy => 0.5 * c * c * (1.0 + (x / c).powi(2)).ln(),
        }
    }

    /// The IRLS weight `w(x) = rho'(x) / x` (1 at `x = 0` for every kernel).
    pub fn weight(&self, x: f64) -> f64 {
        let x = x.abs();
        let c = self.c;
        match self.kind {
            KernelKind::None => 1.0,
            KernelKind::Tukey => {
                if x <= c {
                    let u = 1.0 - (x / c).powi(2);
                    u * u
                } else {
                    0.0
                }
            }
            KernelKind::Huber => {
                if x <= c {
                    1.0
                } else {
                    c / x
                }
            }
            KernelKind::Cauchy => 1.0 / (1.0 + (x / c).powi(2)),
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests fail loudly on purpose
mod tests {
    use super::*;

    fn kernels() -> Vec<Kernel> {
        vec![
            Kernel::NONE,
            Kernel::tukey(TUKEY_DEFAULT_C),
            Kernel::new(KernelKind::Huber, HUBER_DEFAULT_C).unwrap(),
            Kernel::new(KernelKind::Cauchy, 0.7).unwrap(),
            Kernel::tukey(1.0),
        ]
    }

    /// Contract: for every kernel, `w(x) * x` equals the derivative of `rho` (central finite
    /// differences), away from the kinks of Huber and Tukey at `x = c`.
    #[test]
    fn weight_is_derivative_of_loss_over_x() {
        let h = 1e-6;
        for k in kernels() {
            for i in 1..400 {
                let x = i as f64 * 0.025;
                if (x - k.c).abs() < 1e-3 {
                    continue;
                }
                let fd = (k.loss(x + h) - k.loss(x - h)) / (2.0 * h);
                let analytic = k.weight(x) * x;
                assert!(
                    (fd - analytic).abs() < 1e-6 * (1.0 + fd.abs()),
                    "{k:?} at x={x}: finite difference {fd} vs w*x {analytic}"
                );
            }
            assert_eq!(k.loss(0.0), 0.0, "{k:?}");
            assert_eq!(k.weight(0.0), 1.0, "{k:?}");
        }
    }

    #[test]
    fn tukey_matches_paper_eq11_and_rejects_far_residuals() {
        let k = Kernel::tukey(TUKEY_DEFAULT_C);
        let c = TUKEY_DEFAULT_C;
        let x: f64 = 2.0;
        let eq11 = c * c / 6.0 * (1.0 - (1.0 - (x / c).powi(2)).powi(3));
        assert!((k.loss(x) - eq11).abs() < 1e-12);
        assert_eq!(k.loss(10.0), c * c / 6.0);
        assert_eq!(k.weight(c + 1e-9), 0.0);
        assert!(k.weight(1.0) > 0.9);
    }

    #[test]
    fn names_round_trip_and_bad_constants_are_rejected() {
        for kind in [
            KernelKind::None,
            KernelKind::Tukey,
            KernelKind::Huber,
            KernelKind::Cauchy,
        ] {
            assert_eq!(kind.to_string().parse::<KernelKind>().unwrap(), kind);
        }
        assert!("welsch".parse::<KernelKind>().is_err());
        assert!(Kernel::new(KernelKind::Tukey, 0.0).is_err());
        assert!(Kernel::new(KernelKind::Huber, f64::NAN).is_err());
        assert!(Kernel::new(KernelKind::None, 0.0).is_ok());
    }
}
