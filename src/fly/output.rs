//! The command output path: the last step before the wire. Every controller output passes
//! here: NaN or infinity is refused (it never leaves the process), rates and thrust are
//! clamped to Table 1, and the thrust is converted from newtons to the normalised [0, 1] of
//! SET_ATTITUDE_TARGET with the configured [`ThrustModel`] (default linear f_T / 14 N, so
//! hover (m_F + m_L) g / 14 N ≈ 0.792).
//!
//! Rates p, q, r are FRD body [rad/s]; thrust f_T [N] along −z of the body.

use crate::link::messages::{CommandLimits, RateThrustCommand};
use crate::link::thrust::ThrustModel;
use crate::model::{idx, Input, Limits};
use thiserror::Error;

/// A command that was refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum OutputError {
    /// A component was NaN or infinite.
    #[error("refused a non-finite command ({name} = {value}); nothing was sent")]
    NonFinite { name: &'static str, value: f64 },
    /// The encoder refused it (inconsistent limits).
    #[error("refused a command: {0}")]
    Encode(String),
}

/// Clamp, check and convert one input (p, q, r [rad/s], f_T [N]) into a wire setpoint.
pub fn to_setpoint(
    u: &Input,
    limits: &Limits,
    thrust: &ThrustModel,
) -> Result<RateThrustCommand, OutputError> {
    for (name, i) in [
        ("p", idx::P),
        ("q", idx::Q),
        ("r", idx::R),
        ("f_T", idx::FT),
    ] {
        if !u[i].is_finite() {
            return Err(OutputError::NonFinite { name, value: u[i] });
        }
    }
    let r = limits.rate_max;
    let f = u[idx::FT].clamp(limits.thrust_min, limits.thrust_max);
    let n = thrust.normalise(f).map_err(|_| OutputError::NonFinite {
        name: "f_T",
        value: f,
    })?;
    let cl = CommandLimits {
        max_roll_pitch_rate: r,
        max_yaw_rate: r,
        min_thrust: 0.0,
        max_thrust: 1.0,
    };
    RateThrustCommand::new(
        u[idx::P].clamp(-r, r),
        u[idx::Q].clamp(-r, r),
        u[idx::R].clamp(-r, r),
        n,
        &cl,
    )
    .map_err(|e| OutputError::Encode(e.to_string()))
}

/// The input as the vehicle gets it from a wire setpoint: the rates and the normalised
/// thrust rounded to the message's f32, the thrust back in newtons through `thrust`
/// (p, q, r FRD [rad/s], f_T [N]). fly's disturbance observer takes this, and `slung
/// replay` forms the same from the recorded SET_ATTITUDE_TARGET, bit for bit.
pub fn as_received(rates: [f64; 3], thrust_normalised: f64, thrust: &ThrustModel) -> Input {
    let r = rates.map(|v| v as f32 as f64);
    Input::new(
        r[0],
        r[1],
        r[2],
        thrust.thrust_n(thrust_normalised as f32 as f64),
    )
}
