//! Thrust model: maps the collective thrust f_T the controller wants (newtons, along −z of
//! the FRD body) to the normalised thrust in [0, 1] that SET_ATTITUDE_TARGET carries, and
//! back (for the simulated autopilot). Owns the one place where "0.79 at hover" comes from.
//!
//! Curves, with u the normalised thrust and f_max = `max_thrust_n`:
//! - `linear` (default): f_T = u · f_max, so u = f_T / f_max (PX4's MPC_THR_HOVER-style
//!   normalisation when the mixer is thrust-linearised; f_max = 14 N by default);
//! - `quadratic`: f_T = u² · f_max, so u = √(f_T / f_max) — rotor thrust ∝ ω² with motor
//!   speed ω ∝ throttle, the usual raw-ESC case (ArduPilot with `MOT_THST_EXPO` = 0);
//! - `polynomial`: f_T(u) = Σᵢ cᵢ uⁱ newtons (`coeffs`, lowest order first, a bench-test
//!   fit), required strictly increasing on [0, 1]; inverted by bisection. f_max = f_T(1).
//!
//! Thrusts outside [f_T(0), f_T(1)] clamp to 0 or 1; non-finite thrusts are refused.

use serde::{Deserialize, Serialize};

use crate::validate::{self, ConfigError};

/// Shape of the thrust curve.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum ThrustCurve {
    /// u = f_T / f_max.
    #[default]
    Linear,
    /// u = √(f_T / f_max).
    Quadratic,
    /// f_T(u) = Σ cᵢ uⁱ (N), inverted numerically.
    Polynomial,
}

/// Newtons ↔ normalised thrust. See the module doc for the curves.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ThrustModel {
    /// Curve shape: `linear`, `quadratic` or `polynomial`.
    pub curve: ThrustCurve,
    /// Collective thrust at full throttle u = 1, N (linear and quadratic curves).
    pub max_thrust_n: f64,
    /// Polynomial coefficients c₀, c₁, … of f_T(u) in N, lowest order first (polynomial only).
    pub coeffs: Vec<f64>,
}

impl Default for ThrustModel {
    fn default() -> Self {
        ThrustModel {
            curve: ThrustCurve::Linear,
            max_thrust_n: 14.0,
            coeffs: Vec::new(),
        }
    }
}

/// Error for a non-finite thrust request.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("thrust {0} N is not finite")]
pub struct NonFiniteThrust(pub f64);

impl ThrustModel {
    /// Linear model with the given f_max (N).
    pub fn linear(max_thrust_n: f64) -> Self {
        ThrustModel {
            curve: ThrustCurve::Linear,
            max_thrust_n,
            coeffs: Vec::new(),
        }
    }

    /// Quadratic model with the given f_max (N).
    pub fn quadratic(max_thrust_n: f64) -> Self {
        ThrustModel {
            curve: ThrustCurve::Quadratic,
            max_thrust_n,
            coeffs: Vec::new(),
        }
    }

    /// Polynomial model f_T(u) = Σ cᵢ uⁱ (N).
    pub fn polynomial(coeffs: Vec<f64>) -> Self {
        ThrustModel {
            curve: ThrustCurve::Polynomial,
            max_thrust_n: 0.0,
            coeffs,
        }
    }

    /// Check the settings; `prefix` is the TOML path of this table (e.g. `link.thrust`).
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        match self.curve {
            ThrustCurve::Linear | ThrustCurve::Quadratic => {
                validate::positive(&format!("{prefix}.max_thrust_n"), self.max_thrust_n)?;
                if !self.coeffs.is_empty() {
                    return Err(ConfigError::new(
                        format!("{prefix}.coeffs"),
                        format!("{:?}", self.coeffs),
                        "only used with curve = \"polynomial\"; remove it",
                    ));
                }
            }
            ThrustCurve::Polynomial => {
                let f = format!("{prefix}.coeffs");
                if self.coeffs.len() < 2 || self.coeffs.len() > 8 {
                    return Err(ConfigError::new(
                        f,
                        format!("{:?}", self.coeffs),
                        "needs 2 to 8 coefficients (c0, c1, ...)",
                    ));
                }
                for (i, c) in self.coeffs.iter().enumerate() {
                    validate::finite(&format!("{f}[{i}]"), *c)?;
                }
                // Strictly increasing on [0, 1]: sample the curve densely.
                let n = 1000;
                let mut prev = self.eval_poly(0.0);
                for k in 1..=n {
                    let v = self.eval_poly(k as f64 / n as f64);
                    if v <= prev {
                        return Err(ConfigError::new(
                            f,
                            format!("{:?}", self.coeffs),
                            format!(
                                "f_T(u) must be strictly increasing on [0, 1]; it is not near u = {}",
                                k as f64 / n as f64
                            ),
                        ));
                    }
                    prev = v;
                }
                if prev <= 0.0 {
                    return Err(ConfigError::new(
                        f,
                        format!("{:?}", self.coeffs),
                        "f_T(1) must be > 0 N",
                    ));
                }
            }
        }
        Ok(())
    }

    fn eval_poly(&self, u: f64) -> f64 {
        self.coeffs.iter().rev().fold(0.0, |acc, c| acc * u + c)
    }

    /// Collective thrust at u = 1, N.
    pub fn max_thrust_n(&self) -> f64 {
        match self.curve {
            ThrustCurve::Polynomial => self.eval_poly(1.0),
            _ => self.max_thrust_n,
        }
    }

    /// Thrust f_T (N) → normalised u in [0, 1], clamped. Assumes a validated model.
    pub fn normalise(&self, thrust_n: f64) -> Result<f64, NonFiniteThrust> {
        if !thrust_n.is_finite() {
            return Err(NonFiniteThrust(thrust_n));
        }
        let u = match self.curve {
            ThrustCurve::Linear => thrust_n / self.max_thrust_n,
            ThrustCurve::Quadratic => (thrust_n.max(0.0) / self.max_thrust_n).sqrt(),
            ThrustCurve::Polynomial => {
                if thrust_n <= self.eval_poly(0.0) {
                    0.0
                } else if thrust_n >= self.eval_poly(1.0) {
                    1.0
                } else {
                    let (mut lo, mut hi) = (0.0f64, 1.0f64);
                    for _ in 0..60 {
                        let mid = 0.5 * (lo + hi);
                        if self.eval_poly(mid) < thrust_n {
                            lo = mid;
                        } else {
                            hi = mid;
                        }
                    }
                    0.5 * (lo + hi)
                }
            }
        };
        // A degenerate (unvalidated) model can still give NaN: never let it out.
        if u.is_nan() {
            return Err(NonFiniteThrust(thrust_n));
        }
        Ok(u.clamp(0.0, 1.0))
    }

    /// Normalised u (clamped to [0, 1]) → thrust f_T, N. Non-finite u gives 0 N.
    pub fn thrust_n(&self, u: f64) -> f64 {
        if !u.is_finite() {
            return 0.0;
        }
        let u = u.clamp(0.0, 1.0);
        match self.curve {
            ThrustCurve::Linear => u * self.max_thrust_n,
            ThrustCurve::Quadratic => u * u * self.max_thrust_n,
            ThrustCurve::Polynomial => self.eval_poly(u),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_linear_14n_and_hover_normalises_to_0_79() {
        let m = ThrustModel::default();
        m.validate("link.thrust").unwrap();
        assert_eq!(m.max_thrust_n(), 14.0);
        // Issue 5: hover thrust (m_F + m_L) g ≈ 11.06 N normalises to 0.79 under 14 N.
        let u = m.normalise(0.79 * 14.0).unwrap();
        assert!((u - 0.79).abs() < 1e-12);
        assert_eq!(m.normalise(-3.0).unwrap(), 0.0);
        assert_eq!(m.normalise(100.0).unwrap(), 1.0);
        assert!(m.normalise(f64::NAN).is_err());
        assert!(m.normalise(f64::INFINITY).is_err());
    }

    #[test]
    fn quadratic_is_sqrt_and_inverts() {
        let m = ThrustModel::quadratic(14.0);
        m.validate("t").unwrap();
        assert!((m.normalise(3.5).unwrap() - 0.5).abs() < 1e-12);
        for k in 0..=10 {
            let u = k as f64 / 10.0;
            assert!((m.normalise(m.thrust_n(u)).unwrap() - u).abs() < 1e-12);
        }
    }

    #[test]
    fn polynomial_inverts_and_validates_monotonic() {
        let m = ThrustModel::polynomial(vec![0.0, 4.0, 10.0]);
        m.validate("t").unwrap();
        assert_eq!(m.max_thrust_n(), 14.0);
        for k in 0..=20 {
            let u = k as f64 / 20.0;
            assert!((m.normalise(m.thrust_n(u)).unwrap() - u).abs() < 1e-9);
        }
        let bad = ThrustModel::polynomial(vec![0.0, 10.0, -10.0]);
        let e = bad.validate("link.thrust").unwrap_err();
        assert_eq!(e.field, "link.thrust.coeffs");
        assert!(e.reason.contains("strictly increasing"), "{e}");
        let e = ThrustModel::linear(0.0)
            .validate("link.thrust")
            .unwrap_err();
        assert_eq!(e.field, "link.thrust.max_thrust_n");
    }

    #[test]
    fn toml_rejects_unknown_keys() {
        let m: ThrustModel = toml::from_str("curve = \"quadratic\"\nmax_thrust_n = 12.0").unwrap();
        assert_eq!(m, ThrustModel::quadratic(12.0));
        let e = toml::from_str::<ThrustModel>("curve = \"linear\"\nmax_thrust = 12.0").unwrap_err();
        assert!(e.to_string().contains("max_thrust"), "{e}");
    }
}
