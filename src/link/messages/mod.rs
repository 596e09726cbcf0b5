//! Typed MAVLink messages: validated decoding of what we receive into plain structs (SI
//! units, documented frames), and encoders for everything we (or our simulated autopilot)
//! send. Owns the rule that no NaN, infinity or absurd value crosses the link boundary in
//! either direction: decoders reject it with a [`DecodeError`] naming message and field,
//! encoders refuse it with an [`EncodeError`].
//!
//! - `inbound`: what we receive, validated and typed ([`decode`], [`Inbound`]);
//! - `gcs`: what the controller sends (commands, setpoints, mocap forwarding) and the
//!   decoders of those for the simulated autopilot;
//! - `autopilot`: what a (simulated) autopilot sends;
//! - here: the limits, errors, and the checked f32 ↔ f64 conversions all three share.
//!
//! Frames: positions and velocities are NED inertial (x north, y east, z down, height = −z),
//! in metres and m/s; body rates are FRD body (p roll, q pitch, r yaw), in rad/s; a
//! quaternion `[w, x, y, z]` rotates FRD body vectors into NED (Hamilton convention, as
//! MAVLink's `q` fields); Euler angles are ZYX (yaw, pitch, roll), radians.

use mavlink::dialects::ardupilotmega::{
    self as apm, AttitudeTargetTypemask, MavAutopilot, MavCmd, MavEstimatorType, MavFrame,
    MavMessage, MavModeFlag, MavParamType, MavProtocolCapability, MavResult, MavState,
    MavSysStatusSensor, MavSysStatusSensorExtended, MavType, PositionTargetTypemask,
};
use mavlink::MavHeader;
use thiserror::Error;

/// Positions further than this from the origin (m) are absurd for a mocap arena or a
/// local frame, and rejected.
pub const MAX_POSITION_M: f64 = 1.0e5;
/// Speeds above this (m/s) are absurd for a multirotor, and rejected.
pub const MAX_SPEED_M_S: f64 = 1.0e3;
/// Body rates above this (rad/s) are absurd (≈ 16 rev/s), and rejected.
pub const MAX_RATE_RAD_S: f64 = 100.0;
/// Specific forces above this (m/s², 16 g: a multirotor IMU's range) are absurd, and
/// rejected.
pub const MAX_ACCEL_M_S2: f64 = 16.0 * 9.80665;
/// One milli-g, SCALED_IMU's unit of acceleration [m/s²].
pub const MILLI_G_M_S2: f64 = 9.80665e-3;
/// A received quaternion's norm must be within this of 1 (it is then renormalised).
pub const QUAT_NORM_TOL: f64 = 0.1;

/// PX4 main mode OFFBOARD (custom_mode bits 16–23).
pub const PX4_MAIN_MODE_OFFBOARD: u8 = 6;
/// PX4 main mode POSCTL.
pub const PX4_MAIN_MODE_POSCTL: u8 = 3;
/// PX4 main mode AUTO (sub modes below).
pub const PX4_MAIN_MODE_AUTO: u8 = 4;
/// PX4 AUTO sub mode LOITER (hold).
pub const PX4_SUB_MODE_AUTO_LOITER: u8 = 3;
/// PX4 AUTO sub mode LAND.
pub const PX4_SUB_MODE_AUTO_LAND: u8 = 6;
/// ArduCopter mode number GUIDED.
pub const COPTER_MODE_GUIDED: u32 = 4;
/// ArduCopter mode number LAND.
pub const COPTER_MODE_LAND: u32 = 9;
/// ArduCopter mode number BRAKE.
pub const COPTER_MODE_BRAKE: u32 = 17;
/// ArduCopter mode number GUIDED_NOGPS: the mode that accepts SET_ATTITUDE_TARGET with rates
/// and thrust without a position estimate.
pub const COPTER_MODE_GUIDED_NOGPS: u32 = 20;
/// `MAV_MODE_FLAG_CUSTOM_MODE_ENABLED`, param1 of DO_SET_MODE for custom modes.
pub const MODE_FLAG_CUSTOM: u8 = 1;
/// `MAV_MODE_FLAG_SAFETY_ARMED` bit of HEARTBEAT base_mode.
pub const MODE_FLAG_ARMED: u8 = 128;

/// A received message whose content failed validation.
#[derive(Debug, Clone, PartialEq, Error)]
#[error("{message}.{field} = {value}: {reason}")]
pub struct DecodeError {
    /// MAVLink message name, e.g. `ATT_POS_MOCAP`.
    pub message: &'static str,
    /// Field name as in the MAVLink XML, e.g. `q[0]`.
    pub field: String,
    /// Value found, formatted.
    pub value: String,
    /// Rule broken.
    pub reason: String,
}

/// A message we were asked to send whose content is invalid; nothing was built.
#[derive(Debug, Clone, PartialEq, Error)]
#[error("cannot encode {message}.{field} = {value}: {reason}")]
pub struct EncodeError {
    /// MAVLink message name.
    pub message: &'static str,
    /// Field name.
    pub field: String,
    /// Value given, formatted.
    pub value: String,
    /// Rule broken.
    pub reason: String,
}

fn derr(
    message: &'static str,
    field: &str,
    value: impl std::fmt::Debug,
    reason: &str,
) -> DecodeError {
    DecodeError {
        message,
        field: field.to_string(),
        value: format!("{value:?}"),
        reason: reason.to_string(),
    }
}

fn eerr(
    message: &'static str,
    field: &str,
    value: impl std::fmt::Debug,
    reason: &str,
) -> EncodeError {
    EncodeError {
        message,
        field: field.to_string(),
        value: format!("{value:?}"),
        reason: reason.to_string(),
    }
}

/// Check a received float: finite and |v| ≤ limit.
fn rx(message: &'static str, field: &str, v: f32, limit: f64) -> Result<f64, DecodeError> {
    let x = v as f64;
    if !x.is_finite() {
        return Err(derr(message, field, v, "must be finite"));
    }
    if x.abs() > limit {
        return Err(derr(
            message,
            field,
            v,
            &format!("|value| must be <= {limit}"),
        ));
    }
    Ok(x)
}

fn rx3(
    message: &'static str,
    names: [&str; 3],
    v: [f32; 3],
    limit: f64,
) -> Result<[f64; 3], DecodeError> {
    Ok([
        rx(message, names[0], v[0], limit)?,
        rx(message, names[1], v[1], limit)?,
        rx(message, names[2], v[2], limit)?,
    ])
}

/// Validate and renormalise a received quaternion `[w, x, y, z]`.
fn rx_quat(message: &'static str, field: &str, q: [f32; 4]) -> Result<[f64; 4], DecodeError> {
    let mut out = [0.0; 4];
    for i in 0..4 {
        out[i] = rx(message, &format!("{field}[{i}]"), q[i], 2.0)?;
    }
    let n = out.iter().map(|v| v * v).sum::<f64>().sqrt();
    if (n - 1.0).abs() > QUAT_NORM_TOL {
        return Err(derr(
            message,
            field,
            q,
            &format!("norm {n:.4} must be within {QUAT_NORM_TOL} of 1"),
        ));
    }
    for v in &mut out {
        *v /= n;
    }
    Ok(out)
}

/// Check a value we are about to send: finite and |v| ≤ limit; returns it as f32.
fn tx(message: &'static str, field: &str, v: f64, limit: f64) -> Result<f32, EncodeError> {
    if !v.is_finite() {
        return Err(eerr(message, field, v, "must be finite"));
    }
    if v.abs() > limit {
        return Err(eerr(
            message,
            field,
            v,
            &format!("|value| must be <= {limit}"),
        ));
    }
    Ok(v as f32)
}

fn tx3(
    message: &'static str,
    names: [&str; 3],
    v: [f64; 3],
    limit: f64,
) -> Result<[f32; 3], EncodeError> {
    Ok([
        tx(message, names[0], v[0], limit)?,
        tx(message, names[1], v[1], limit)?,
        tx(message, names[2], v[2], limit)?,
    ])
}

fn tx_quat(message: &'static str, q: [f64; 4]) -> Result<[f32; 4], EncodeError> {
    let mut out = [0f32; 4];
    for i in 0..4 {
        out[i] = tx(message, &format!("q[{i}]"), q[i], 2.0)?;
    }
    let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    if (n - 1.0).abs() > QUAT_NORM_TOL {
        return Err(eerr(
            message,
            "q",
            q,
            &format!("norm {n:.4} must be within {QUAT_NORM_TOL} of 1"),
        ));
    }
    for v in &mut out {
        *v = (*v as f64 / n) as f32;
    }
    Ok(out)
}

/// Quaternion `[w, x, y, z]` (FRD body → NED) from ZYX Euler angles (rad).
pub fn quat_from_euler(roll: f64, pitch: f64, yaw: f64) -> [f64; 4] {
    let (sr, cr) = (roll / 2.0).sin_cos();
    let (sp, cp) = (pitch / 2.0).sin_cos();
    let (sy, cy) = (yaw / 2.0).sin_cos();
    [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]
}

/// ZYX Euler angles `(roll, pitch, yaw)` (rad) from a unit quaternion `[w, x, y, z]`.
pub fn euler_from_quat(q: [f64; 4]) -> (f64, f64, f64) {
    let [w, x, y, z] = q;
    let roll = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
    let pitch = (2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin();
    let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
    (roll, pitch, yaw)
}

/// A MAVLink char array of 1–N printable ASCII characters (names, parameter ids).
fn char_array<const N: usize>(
    message: &'static str,
    field: &str,
    s: &str,
) -> Result<mavlink::types::CharArray<N>, EncodeError> {
    if s.is_empty() || s.len() > N || !s.bytes().all(|b| b.is_ascii_graphic()) {
        return Err(eerr(
            message,
            field,
            s,
            &format!("must be 1-{N} printable ASCII characters"),
        ));
    }
    let mut a = [0u8; N];
    a[..s.len()].copy_from_slice(s.as_bytes());
    Ok(mavlink::types::CharArray::new(a))
}

mod autopilot;
mod gcs;
mod inbound;
mod statustext;

pub use autopilot::*;
pub use gcs::*;
pub use inbound::*;
pub use statustext::{text_messages, TextAssembler};
