//! The z integrator in parallel to the MPC (paper section 5.1): it absorbs a thrust
//! miscalibration that the MPC, whose model has the nominal hover thrust, would otherwise
//! answer with a steady z offset.
//!
//! f_T ← f_T + k_i ∫ (z − z*) dt, with z NED (down): a vehicle below its reference
//! (z > z*) integrates a positive correction, more thrust. Anti-windup, both ways:
//! - the correction k_i·I is clamped to ±`max_correction_n`;
//! - conditional integration: while the corrected thrust is saturated at a Table 1 bound,
//!   the integral does not grow further in the saturating direction.
//!
//! The integrator only integrates when told to (`active`): the sequencer freezes it on the
//! ground, at takeoff and in failsafes. Pure: dt is an argument. `fly` (beside its
//! disturbance observer, off by default there) and `sim` both run it (`[fly.z_integrator]`,
//! `[sim.z_integrator]`).

use crate::model::{idx, Input, Limits};
use crate::validate::{self, ConfigError};
use serde::{Deserialize, Serialize};

/// The z integrator in parallel to the MPC (paper section 5.1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ZIntegratorConfig {
    /// Integrate at all [-] (off by default: `fly` uses `[fly.offset_free]` instead).
    pub enabled: bool,
    /// Integral gain k_i: thrust += k_i ∫ (z − z*) dt [N/(m·s)].
    pub k_i: f64,
    /// Largest |thrust correction| the integral may hold (anti-windup clamp) [N].
    pub max_correction_n: f64,
}

impl Default for ZIntegratorConfig {
    fn default() -> Self {
        ZIntegratorConfig {
            enabled: true,
            k_i: 4.0,
            max_correction_n: 3.0,
        }
    }
}

impl ZIntegratorConfig {
    /// Check every field; `prefix` is the TOML section name.
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        validate::within(&format!("{prefix}.k_i"), self.k_i, 0.0, 100.0)?;
        validate::non_negative(&format!("{prefix}.max_correction_n"), self.max_correction_n)
    }
}

/// State of the z integrator.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ZIntegrator {
    /// ∫ (z − z*) dt [m·s].
    integral: f64,
}

impl ZIntegrator {
    /// A zero integral.
    pub fn new() -> Self {
        Self::default()
    }

    /// The current thrust correction k_i·I [N].
    pub fn correction_n(&self, cfg: &ZIntegratorConfig) -> f64 {
        if cfg.enabled {
            (cfg.k_i * self.integral).clamp(-cfg.max_correction_n, cfg.max_correction_n)
        } else {
            0.0
        }
    }

    /// Reset the integral to zero.
    pub fn reset(&mut self) {
        self.integral = 0.0;
    }

    /// Integrate the z error `z_error` = z − z\* (NED [m]: positive when the vehicle is
    /// below its reference) over `dt` [s] when `active`, and return `u` with the corrected
    /// thrust, clamped to `limits`. A non-finite error or dt leaves the integral unchanged.
    pub fn apply(
        &mut self,
        cfg: &ZIntegratorConfig,
        dt: f64,
        z_error: f64,
        u: &Input,
        limits: &Limits,
        active: bool,
    ) -> Input {
        let mut out = *u;
        if !cfg.enabled {
            return out;
        }
        let e = z_error;
        if active && e.is_finite() && dt.is_finite() && dt > 0.0 {
            let before = u[idx::FT] + self.correction_n(cfg);
            let sat_high = before >= limits.thrust_max && e > 0.0;
            let sat_low = before <= limits.thrust_min && e < 0.0;
            if !(sat_high || sat_low) {
                self.integral += e * dt;
                // Clamp the integral itself, so it never holds more than the correction clamp.
                if cfg.k_i > 0.0 {
                    let lim = cfg.max_correction_n / cfg.k_i;
                    self.integral = self.integral.clamp(-lim, lim);
                }
            }
        }
        out[idx::FT] =
            (u[idx::FT] + self.correction_n(cfg)).clamp(limits.thrust_min, limits.thrust_max);
        out
    }
}
