//! Physical parameters (paper Table 3) and the flight envelope (paper Table 1).
//!
//! Units are SI throughout. Frames: NED inertial (z down, height = −z), FRD body.

use crate::validate::{self, ConfigError};
use serde::{Deserialize, Serialize};

/// Physical parameters of vehicle, cable and load (paper Table 3, with g = 9.81 m/s² and
/// ρ in kg/m³; see ERRATA).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Params {
    /// Mass of the vehicle m_F [kg].
    pub m_f: f64,
    /// Mass of the load m_L [kg].
    pub m_l: f64,
    /// Cable length l [m].
    pub cable_length: f64,
    /// Cross-section area of the load A_L [m²].
    pub load_area: f64,
    /// Drag coefficient of the load C_D,L [-], referred to `load_area`.
    pub load_drag_coefficient: f64,
    /// Linear drag of the vehicle c_F [kg/s]: f_D,F = −c_F ṙ, NED, in still air (rotor
    /// drag, linear in the airspeed at low speed; ArduPilot's SITL frames have it). 0 (the
    /// paper's model, Table 3) leaves the vehicle without drag.
    pub vehicle_drag: f64,
    /// Gravitational acceleration g [m/s²].
    pub g: f64,
    /// Density of the air ρ [kg/m³].
    pub air_density: f64,
    /// Number of rotors N_R [-] (informational; the model uses collective thrust, eq. 5).
    pub n_rotors: u32,
}

impl Default for Params {
    fn default() -> Self {
        Params {
            m_f: 0.93,
            m_l: 0.2,
            cable_length: 1.0,
            load_area: 0.0142,
            load_drag_coefficient: 1.2,
            vehicle_drag: 0.0,
            g: 9.81,
            air_density: 1.184,
            n_rotors: 4,
        }
    }
}

impl Params {
    /// Hover thrust f_T,0 = (m_F + m_L) g [N] (eq. 35).
    pub fn hover_thrust(&self) -> f64 {
        (self.m_f + self.m_l) * self.g
    }

    /// Reduced mass m_F m_L / (m_F + m_L) [kg] (ERRATA, closed form).
    pub fn reduced_mass(&self) -> f64 {
        self.m_f * self.m_l / (self.m_f + self.m_l)
    }

    /// Drag factor k with f_D,L = −k |v_L| v_L [kg/m] (eq. 12).
    pub fn drag_factor(&self) -> f64 {
        0.5 * self.load_drag_coefficient * self.air_density * self.load_area
    }

    /// Linearised swing-mode frequency at hover √(g (m_F+m_L)/(m_F l)) [rad/s].
    pub fn swing_frequency(&self) -> f64 {
        (self.g * (self.m_f + self.m_l) / (self.m_f * self.cable_length)).sqrt()
    }

    /// Check every field; `prefix` is the TOML section name used in messages.
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        let f = |n: &str| format!("{prefix}.{n}");
        validate::positive(&f("m_f"), self.m_f)?;
        validate::positive(&f("m_l"), self.m_l)?;
        validate::positive(&f("cable_length"), self.cable_length)?;
        validate::non_negative(&f("load_area"), self.load_area)?;
        validate::non_negative(&f("load_drag_coefficient"), self.load_drag_coefficient)?;
        validate::within(&f("vehicle_drag"), self.vehicle_drag, 0.0, 100.0)?;
        validate::positive(&f("g"), self.g)?;
        validate::non_negative(&f("air_density"), self.air_density)?;
        if self.n_rotors == 0 {
            return Err(ConfigError::new(f("n_rotors"), 0, "must be >= 1"));
        }
        Ok(())
    }
}

/// The flight envelope of paper Table 1: the constraints of the high-level MPC, the clip
/// of the LQR, and the geofence in z.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Limits {
    /// Lowest allowed z [m, NED]. Table 1: height −z ≤ 4 m, so z ≥ −4.
    pub z_min: f64,
    /// Highest allowed z [m, NED]. Table 1: height −z ≥ 0, so z ≤ 0.
    pub z_max: f64,
    /// Roll bound |φ| ≤ roll_max [rad]. Table 1: π/6.
    pub roll_max: f64,
    /// Pitch bound |θ| ≤ pitch_max [rad]. Table 1: π/6.
    pub pitch_max: f64,
    /// Body-rate bound |p|, |q|, |r| ≤ rate_max [rad/s], FRD. Table 1: π.
    pub rate_max: f64,
    /// Lowest collective thrust [N]. Table 1: 0.
    pub thrust_min: f64,
    /// Highest collective thrust f_T,max [N]. Table 1: 14 (DJI F330, 3S).
    pub thrust_max: f64,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            z_min: -4.0,
            z_max: 0.0,
            roll_max: std::f64::consts::FRAC_PI_6,
            pitch_max: std::f64::consts::FRAC_PI_6,
            rate_max: std::f64::consts::PI,
            thrust_min: 0.0,
            thrust_max: 14.0,
        }
    }
}

impl Limits {
    /// Lower input bounds (p, q, r, f_T) [rad/s, rad/s, rad/s, N].
    pub fn u_min(&self) -> [f64; 4] {
        [
            -self.rate_max,
            -self.rate_max,
            -self.rate_max,
            self.thrust_min,
        ]
    }

    /// Upper input bounds (p, q, r, f_T) [rad/s, rad/s, rad/s, N].
    pub fn u_max(&self) -> [f64; 4] {
        [self.rate_max, self.rate_max, self.rate_max, self.thrust_max]
    }

    /// Check every field and the consistency with the vehicle's hover thrust.
    pub fn validate(&self, prefix: &str, params: &Params) -> Result<(), ConfigError> {
        let f = |n: &str| format!("{prefix}.{n}");
        validate::finite(&f("z_min"), self.z_min)?;
        validate::finite(&f("z_max"), self.z_max)?;
        if self.z_min >= self.z_max {
            return Err(ConfigError::new(
                f("z_min"),
                self.z_min,
                format!("must be < {} = z_max", self.z_max),
            ));
        }
        validate::within(&f("roll_max"), self.roll_max, 1e-3, 1.5)?;
        validate::within(&f("pitch_max"), self.pitch_max, 1e-3, 1.5)?;
        validate::positive(&f("rate_max"), self.rate_max)?;
        validate::non_negative(&f("thrust_min"), self.thrust_min)?;
        validate::positive(&f("thrust_max"), self.thrust_max)?;
        let hover = params.hover_thrust();
        if self.thrust_max <= hover {
            return Err(ConfigError::new(
                f("thrust_max"),
                self.thrust_max,
                format!(
                    "must exceed the hover thrust (m_f + m_l) g = {hover:.3} N, or the vehicle cannot hover"
                ),
            ));
        }
        if self.thrust_min >= hover {
            return Err(ConfigError::new(
                f("thrust_min"),
                self.thrust_min,
                format!("must be below the hover thrust {hover:.3} N"),
            ));
        }
        Ok(())
    }
}
