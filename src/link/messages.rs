//! Typed MAVLink messages: validated decoding of what we receive into plain structs (SI
//! units, documented frames), and encoders for everything we (or our simulated autopilot)
//! send. Owns the rule that no NaN, infinity or absurd value crosses the link boundary in
//! either direction: decoders reject it with a [`DecodeError`] naming message and field,
//! encoders refuse it with an [`EncodeError`].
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

/// Who a HEARTBEAT's autopilot field says the sender is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum AutopilotKind {
    /// PX4 (`MAV_AUTOPILOT_PX4`).
    Px4,
    /// ArduPilot (`MAV_AUTOPILOT_ARDUPILOTMEGA`).
    ArduPilot,
    /// Not an autopilot: a GCS, a mocap bridge, a companion (`MAV_AUTOPILOT_INVALID`).
    NotAnAutopilot,
    /// Any other autopilot value.
    Other(MavAutopilot),
}

impl AutopilotKind {
    fn from_mav(a: MavAutopilot) -> Self {
        match a {
            MavAutopilot::MAV_AUTOPILOT_PX4 => AutopilotKind::Px4,
            MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA => AutopilotKind::ArduPilot,
            MavAutopilot::MAV_AUTOPILOT_INVALID => AutopilotKind::NotAnAutopilot,
            other => AutopilotKind::Other(other),
        }
    }

    /// The MAVLink enum value.
    pub fn to_mav(self) -> MavAutopilot {
        match self {
            AutopilotKind::Px4 => MavAutopilot::MAV_AUTOPILOT_PX4,
            AutopilotKind::ArduPilot => MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            AutopilotKind::NotAnAutopilot => MavAutopilot::MAV_AUTOPILOT_INVALID,
            AutopilotKind::Other(v) => v,
        }
    }
}

/// What a HEARTBEAT tells about its sender.
#[derive(Debug, Clone, PartialEq)]
pub struct HeartbeatInfo {
    /// Sender system id.
    pub sysid: u8,
    /// Sender component id.
    pub compid: u8,
    /// Autopilot family.
    pub autopilot: AutopilotKind,
    /// Vehicle type (`MAV_TYPE_QUADROTOR`, `MAV_TYPE_GCS`, …).
    pub vehicle_type: MavType,
    /// Raw base_mode bits.
    pub base_mode: u8,
    /// Motors armed (`MAV_MODE_FLAG_SAFETY_ARMED` in base_mode).
    pub armed: bool,
    /// Autopilot-specific mode (PX4: main mode bits 16–23, sub mode 24–31; ArduPilot: the
    /// vehicle's mode number).
    pub custom_mode: u32,
    /// System state (boot, standby, active, critical, …).
    pub system_status: MavState,
}

impl HeartbeatInfo {
    /// PX4 main mode (custom_mode bits 16–23), e.g. 6 = OFFBOARD.
    pub fn px4_main_mode(&self) -> u8 {
        ((self.custom_mode >> 16) & 0xFF) as u8
    }

    /// PX4 sub mode (custom_mode bits 24–31), meaningful for AUTO.
    pub fn px4_sub_mode(&self) -> u8 {
        ((self.custom_mode >> 24) & 0xFF) as u8
    }

    /// True when a PX4 sender reports OFFBOARD.
    pub fn is_px4_offboard(&self) -> bool {
        self.autopilot == AutopilotKind::Px4 && self.px4_main_mode() == PX4_MAIN_MODE_OFFBOARD
    }

    /// ArduPilot mode number (custom_mode), when the sender is ArduPilot.
    pub fn ardupilot_mode(&self) -> Option<u32> {
        (self.autopilot == AutopilotKind::ArduPilot).then_some(self.custom_mode)
    }

    /// True when an ArduPilot sender reports GUIDED_NOGPS (mode 20).
    pub fn is_ardupilot_guided_nogps(&self) -> bool {
        self.ardupilot_mode() == Some(COPTER_MODE_GUIDED_NOGPS)
    }

    /// True when the sender is a flight controller (not a GCS or other non-autopilot).
    pub fn is_autopilot(&self) -> bool {
        self.autopilot != AutopilotKind::NotAnAutopilot
            && self.vehicle_type != MavType::MAV_TYPE_GCS
    }
}

/// PX4 custom_mode value for a main mode and sub mode (bits 16–23 and 24–31).
pub fn px4_custom_mode(main: u8, sub: u8) -> u32 {
    ((main as u32) << 16) | ((sub as u32) << 24)
}

/// Name of an ArduCopter mode number, for messages.
pub fn copter_mode_name(mode: u32) -> &'static str {
    match mode {
        0 => "STABILIZE",
        1 => "ACRO",
        2 => "ALT_HOLD",
        3 => "AUTO",
        4 => "GUIDED",
        5 => "LOITER",
        6 => "RTL",
        7 => "CIRCLE",
        9 => "LAND",
        11 => "DRIFT",
        13 => "SPORT",
        14 => "FLIP",
        15 => "AUTOTUNE",
        16 => "POSHOLD",
        17 => "BRAKE",
        18 => "THROW",
        19 => "AVOID_ADSB",
        20 => "GUIDED_NOGPS",
        21 => "SMART_RTL",
        _ => "UNKNOWN",
    }
}

/// A COMMAND_ACK.
#[derive(Debug, Clone, PartialEq)]
pub struct CommandAckInfo {
    /// Command acknowledged.
    pub command: MavCmd,
    /// Result.
    pub result: MavResult,
    /// Progress (0–100) when in progress, 255 if unknown.
    pub progress: u8,
    /// Command-specific extra result.
    pub result_param2: i32,
    /// System the ack is addressed to (0 when the sender did not fill it).
    pub target_system: u8,
    /// Component the ack is addressed to.
    pub target_component: u8,
}

impl CommandAckInfo {
    /// Result in words, for error messages.
    pub fn result_text(&self) -> &'static str {
        result_text(self.result)
    }
}

/// A MAV_RESULT in words.
pub fn result_text(r: MavResult) -> &'static str {
    match r {
        MavResult::MAV_RESULT_ACCEPTED => "accepted",
        MavResult::MAV_RESULT_TEMPORARILY_REJECTED => "temporarily rejected",
        MavResult::MAV_RESULT_DENIED => "denied",
        MavResult::MAV_RESULT_UNSUPPORTED => "unsupported",
        MavResult::MAV_RESULT_FAILED => "failed",
        MavResult::MAV_RESULT_IN_PROGRESS => "in progress",
        MavResult::MAV_RESULT_CANCELLED => "cancelled",
        _ => "other result",
    }
}

/// A rigid-body pose from motion capture (ATT_POS_MOCAP). The body is identified by the
/// sender's (sysid, compid).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MocapSample {
    /// Sender system id.
    pub sysid: u8,
    /// Sender component id.
    pub compid: u8,
    /// Sample time, µs (sender's clock: Unix or boot time).
    pub time_usec: u64,
    /// Attitude quaternion `[w, x, y, z]`, FRD body → NED, unit norm.
    pub q: [f64; 4],
    /// Position NED, m.
    pub position_ned: [f64; 3],
}

/// Which frame an ODOMETRY pose is in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PoseFrame {
    /// `MAV_FRAME_LOCAL_NED`: north-east-down.
    LocalNed,
    /// `MAV_FRAME_LOCAL_FRD`: forward-right-down aligned with the vehicle at start (PX4's
    /// usual external-vision frame); NED up to a constant yaw.
    LocalFrd,
}

/// Which frame an ODOMETRY velocity is in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VelocityFrame {
    /// Same local frame as the pose (`MAV_FRAME_LOCAL_NED` / `LOCAL_FRD`).
    Local,
    /// FRD body frame (`MAV_FRAME_BODY_FRD`).
    BodyFrd,
}

/// A vehicle pose from ODOMETRY.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Odometry {
    /// Sender system id.
    pub sysid: u8,
    /// Sender component id.
    pub compid: u8,
    /// Sample time, µs.
    pub time_usec: u64,
    /// Frame of position and attitude.
    pub frame: PoseFrame,
    /// Position in `frame`, m.
    pub position: [f64; 3],
    /// Attitude `[w, x, y, z]`, FRD body → `frame`, unit norm.
    pub q: [f64; 4],
    /// Frame of `velocity`.
    pub velocity_frame: VelocityFrame,
    /// Linear velocity, m/s; `None` when the sender marked it unknown (all NaN).
    pub velocity: Option<[f64; 3]>,
    /// Body rates p, q, r (FRD), rad/s; `None` when all NaN.
    pub body_rates: Option<[f64; 3]>,
    /// Estimator that produced it.
    pub estimator_type: MavEstimatorType,
    /// Reset counter: increments when the sender's frame jumped.
    pub reset_counter: u8,
}

/// A vehicle pose from VISION_POSITION_ESTIMATE (local NED frame, Euler angles).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VisionPose {
    /// Sender system id.
    pub sysid: u8,
    /// Sender component id.
    pub compid: u8,
    /// Sample time, µs.
    pub time_usec: u64,
    /// Position NED, m.
    pub position_ned: [f64; 3],
    /// Attitude `[w, x, y, z]`, FRD body → NED, from the message's roll, pitch, yaw.
    pub q: [f64; 4],
    /// Reset counter.
    pub reset_counter: u8,
}

/// The autopilot's local position estimate (LOCAL_POSITION_NED).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalPositionNed {
    /// Sender system id.
    pub sysid: u8,
    /// Autopilot boot time, ms.
    pub time_boot_ms: u32,
    /// Position NED, m.
    pub position_ned: [f64; 3],
    /// Velocity NED, m/s.
    pub velocity_ned: [f64; 3],
}

/// The autopilot's attitude estimate (ATTITUDE).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeInfo {
    /// Sender system id.
    pub sysid: u8,
    /// Autopilot boot time, ms.
    pub time_boot_ms: u32,
    /// ZYX Euler angles roll, pitch, yaw (rad), FRD body relative to NED.
    pub euler: [f64; 3],
    /// The same attitude as a quaternion `[w, x, y, z]`, FRD body → NED.
    pub q: [f64; 4],
    /// Body rates p, q, r (FRD), rad/s.
    pub body_rates: [f64; 3],
}

/// A parameter value (PARAM_VALUE).
#[derive(Debug, Clone, PartialEq)]
pub struct ParamValueInfo {
    /// Sender system id.
    pub sysid: u8,
    /// Sender component id.
    pub compid: u8,
    /// Parameter name (up to 16 ASCII characters).
    pub name: String,
    /// Raw `param_value` float. For integer types this is either a C cast (ArduPilot) or
    /// the integer's bytes reinterpreted (PX4, "bytewise"), which may even be NaN: use
    /// [`ParamValueInfo::as_int`] for integers.
    pub raw_value: f32,
    /// Declared type.
    pub param_type: MavParamType,
    /// Total number of parameters.
    pub param_count: u16,
    /// Index of this one.
    pub param_index: u16,
}

/// How an autopilot packs integer parameters into PARAM_VALUE's float.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ParamEncoding {
    /// Value converted by a C cast (ArduPilot).
    CCast,
    /// Integer bytes copied into the float (PX4).
    Bytewise,
}

impl ParamValueInfo {
    /// The value as an integer, decoded per `encoding`; `None` for float parameters or
    /// when a C-cast value is not integral.
    pub fn as_int(&self, encoding: ParamEncoding) -> Option<i64> {
        let bits = self.raw_value.to_bits();
        let int_from_bits = |b: u32| -> i64 {
            match self.param_type {
                MavParamType::MAV_PARAM_TYPE_UINT8 => (b & 0xFF) as i64,
                MavParamType::MAV_PARAM_TYPE_INT8 => (b & 0xFF) as u8 as i8 as i64,
                MavParamType::MAV_PARAM_TYPE_UINT16 => (b & 0xFFFF) as i64,
                MavParamType::MAV_PARAM_TYPE_INT16 => (b & 0xFFFF) as u16 as i16 as i64,
                MavParamType::MAV_PARAM_TYPE_UINT32 => b as i64,
                _ => b as i32 as i64,
            }
        };
        match self.param_type {
            MavParamType::MAV_PARAM_TYPE_REAL32 | MavParamType::MAV_PARAM_TYPE_REAL64 => None,
            _ => match encoding {
                ParamEncoding::Bytewise => Some(int_from_bits(bits)),
                ParamEncoding::CCast => {
                    let v = self.raw_value as f64;
                    (v.is_finite() && v.fract() == 0.0 && v.abs() < 9.0e15).then_some(v as i64)
                }
            },
        }
    }

    /// The value as a float, for REAL32 parameters (finite, checked on decode).
    pub fn as_f32(&self) -> Option<f32> {
        matches!(self.param_type, MavParamType::MAV_PARAM_TYPE_REAL32).then_some(self.raw_value)
    }
}

/// Everything we decode from the link. Messages we do not use decode to `None`.
#[derive(Debug, Clone, PartialEq)]
pub enum Inbound {
    /// HEARTBEAT.
    Heartbeat(HeartbeatInfo),
    /// COMMAND_ACK.
    CommandAck(CommandAckInfo),
    /// ATT_POS_MOCAP.
    Mocap(MocapSample),
    /// ODOMETRY.
    Odometry(Odometry),
    /// VISION_POSITION_ESTIMATE.
    Vision(VisionPose),
    /// LOCAL_POSITION_NED.
    LocalPosition(LocalPositionNed),
    /// ATTITUDE.
    Attitude(AttitudeInfo),
    /// PARAM_VALUE.
    ParamValue(ParamValueInfo),
}

/// An optional vector: all finite (checked against `limit`), or all NaN (= unknown).
fn rx_opt3(
    message: &'static str,
    names: [&str; 3],
    v: [f32; 3],
    limit: f64,
) -> Result<Option<[f64; 3]>, DecodeError> {
    if v.iter().all(|x| x.is_nan()) {
        Ok(None)
    } else {
        rx3(message, names, v, limit).map(Some)
    }
}

/// Validate and convert one received message. `header` is the frame's sender. Returns
/// `Ok(None)` for messages this module does not interpret.
pub fn decode(header: &MavHeader, msg: &MavMessage) -> Result<Option<Inbound>, DecodeError> {
    let sysid = header.system_id as u8;
    let compid = header.component_id;
    Ok(Some(match msg {
        MavMessage::HEARTBEAT(d) => Inbound::Heartbeat(HeartbeatInfo {
            sysid,
            compid,
            autopilot: AutopilotKind::from_mav(d.autopilot),
            vehicle_type: d.mavtype,
            base_mode: d.base_mode.bits(),
            armed: d
                .base_mode
                .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED),
            custom_mode: d.custom_mode,
            system_status: d.system_status,
        }),
        MavMessage::COMMAND_ACK(d) => Inbound::CommandAck(CommandAckInfo {
            command: d.command,
            result: d.result,
            progress: d.progress,
            result_param2: d.result_param2,
            target_system: d.target_system,
            target_component: d.target_component,
        }),
        MavMessage::ATT_POS_MOCAP(d) => {
            const M: &str = "ATT_POS_MOCAP";
            Inbound::Mocap(MocapSample {
                sysid,
                compid,
                time_usec: d.time_usec,
                q: rx_quat(M, "q", d.q)?,
                position_ned: rx3(M, ["x", "y", "z"], [d.x, d.y, d.z], MAX_POSITION_M)?,
            })
        }
        MavMessage::ODOMETRY(d) => {
            const M: &str = "ODOMETRY";
            let frame = match d.frame_id {
                MavFrame::MAV_FRAME_LOCAL_NED => PoseFrame::LocalNed,
                MavFrame::MAV_FRAME_LOCAL_FRD => PoseFrame::LocalFrd,
                other => {
                    return Err(derr(
                        M,
                        "frame_id",
                        other,
                        "must be MAV_FRAME_LOCAL_NED or MAV_FRAME_LOCAL_FRD",
                    ))
                }
            };
            let velocity_frame = match d.child_frame_id {
                MavFrame::MAV_FRAME_BODY_FRD => VelocityFrame::BodyFrd,
                f if f == d.frame_id => VelocityFrame::Local,
                other => {
                    return Err(derr(
                        M,
                        "child_frame_id",
                        other,
                        "must be MAV_FRAME_BODY_FRD or the same as frame_id",
                    ))
                }
            };
            Inbound::Odometry(Odometry {
                sysid,
                compid,
                time_usec: d.time_usec,
                frame,
                position: rx3(M, ["x", "y", "z"], [d.x, d.y, d.z], MAX_POSITION_M)?,
                q: rx_quat(M, "q", d.q)?,
                velocity_frame,
                velocity: rx_opt3(M, ["vx", "vy", "vz"], [d.vx, d.vy, d.vz], MAX_SPEED_M_S)?,
                body_rates: rx_opt3(
                    M,
                    ["rollspeed", "pitchspeed", "yawspeed"],
                    [d.rollspeed, d.pitchspeed, d.yawspeed],
                    MAX_RATE_RAD_S,
                )?,
                estimator_type: d.estimator_type,
                reset_counter: d.reset_counter,
            })
        }
        MavMessage::VISION_POSITION_ESTIMATE(d) => {
            const M: &str = "VISION_POSITION_ESTIMATE";
            let roll = rx(M, "roll", d.roll, std::f64::consts::PI + 1e-3)?;
            let pitch = rx(M, "pitch", d.pitch, std::f64::consts::FRAC_PI_2 + 1e-3)?;
            let yaw = rx(M, "yaw", d.yaw, 2.0 * std::f64::consts::PI + 1e-3)?;
            Inbound::Vision(VisionPose {
                sysid,
                compid,
                time_usec: d.usec,
                position_ned: rx3(M, ["x", "y", "z"], [d.x, d.y, d.z], MAX_POSITION_M)?,
                q: quat_from_euler(roll, pitch, yaw),
                reset_counter: d.reset_counter,
            })
        }
        MavMessage::LOCAL_POSITION_NED(d) => {
            const M: &str = "LOCAL_POSITION_NED";
            Inbound::LocalPosition(LocalPositionNed {
                sysid,
                time_boot_ms: d.time_boot_ms,
                position_ned: rx3(M, ["x", "y", "z"], [d.x, d.y, d.z], MAX_POSITION_M)?,
                velocity_ned: rx3(M, ["vx", "vy", "vz"], [d.vx, d.vy, d.vz], MAX_SPEED_M_S)?,
            })
        }
        MavMessage::ATTITUDE(d) => {
            const M: &str = "ATTITUDE";
            let roll = rx(M, "roll", d.roll, std::f64::consts::PI + 1e-3)?;
            let pitch = rx(M, "pitch", d.pitch, std::f64::consts::FRAC_PI_2 + 1e-3)?;
            let yaw = rx(M, "yaw", d.yaw, 2.0 * std::f64::consts::PI + 1e-3)?;
            Inbound::Attitude(AttitudeInfo {
                sysid,
                time_boot_ms: d.time_boot_ms,
                euler: [roll, pitch, yaw],
                q: quat_from_euler(roll, pitch, yaw),
                body_rates: rx3(
                    M,
                    ["rollspeed", "pitchspeed", "yawspeed"],
                    [d.rollspeed, d.pitchspeed, d.yawspeed],
                    MAX_RATE_RAD_S,
                )?,
            })
        }
        MavMessage::PARAM_VALUE(d) => {
            const M: &str = "PARAM_VALUE";
            let name = match d.param_id.to_str() {
                Ok(s) if !s.is_empty() && s.bytes().all(|b| b.is_ascii_graphic()) => s.to_string(),
                _ => {
                    return Err(derr(
                        M,
                        "param_id",
                        &d.param_id[..],
                        "must be 1-16 printable ASCII characters",
                    ))
                }
            };
            let is_float = matches!(
                d.param_type,
                MavParamType::MAV_PARAM_TYPE_REAL32 | MavParamType::MAV_PARAM_TYPE_REAL64
            );
            if is_float && !d.param_value.is_finite() {
                return Err(derr(
                    M,
                    "param_value",
                    d.param_value,
                    "must be finite for a REAL parameter",
                ));
            }
            Inbound::ParamValue(ParamValueInfo {
                sysid,
                compid,
                name,
                raw_value: d.param_value,
                param_type: d.param_type,
                param_count: d.param_count,
                param_index: d.param_index,
            })
        }
        _ => return Ok(None),
    }))
}

// ---------------------------------------------------------------------------------------
// Encoders: what the controller sends.
// ---------------------------------------------------------------------------------------

/// Who a command is addressed to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Target {
    /// Target system id.
    pub system: u8,
    /// Target component id (1 = autopilot).
    pub component: u8,
}

/// Limits a [`RateThrustCommand`] is clamped to before it can exist.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandLimits {
    /// Max |p|, |q| (roll, pitch rate), rad/s.
    pub max_roll_pitch_rate: f64,
    /// Max |r| (yaw rate), rad/s.
    pub max_yaw_rate: f64,
    /// Normalised thrust floor, in [0, 1].
    pub min_thrust: f64,
    /// Normalised thrust ceiling, in [0, 1].
    pub max_thrust: f64,
}

impl Default for CommandLimits {
    fn default() -> Self {
        CommandLimits {
            max_roll_pitch_rate: 4.0,
            max_yaw_rate: 2.0,
            min_thrust: 0.0,
            max_thrust: 1.0,
        }
    }
}

/// A body-rate + thrust setpoint that is finite and within limits by construction: the only
/// constructor validates (rejecting NaN/inf) and clamps. Rates are FRD body, rad/s; thrust is
/// normalised to [0, 1] (see `ThrustModel`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RateThrustCommand {
    rates: [f64; 3],
    thrust: f64,
}

impl RateThrustCommand {
    /// Validate and clamp. Any non-finite input, or non-finite or inconsistent limits, is an
    /// error and no command is built.
    pub fn new(
        p: f64,
        q: f64,
        r: f64,
        thrust: f64,
        limits: &CommandLimits,
    ) -> Result<Self, EncodeError> {
        const M: &str = "SET_ATTITUDE_TARGET";
        let l = limits;
        for (name, v) in [
            ("limits.max_roll_pitch_rate", l.max_roll_pitch_rate),
            ("limits.max_yaw_rate", l.max_yaw_rate),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(eerr(M, name, v, "must be finite and >= 0"));
            }
        }
        if !(l.min_thrust.is_finite()
            && l.max_thrust.is_finite()
            && 0.0 <= l.min_thrust
            && l.min_thrust <= l.max_thrust
            && l.max_thrust <= 1.0)
        {
            return Err(eerr(
                M,
                "limits.thrust",
                (l.min_thrust, l.max_thrust),
                "need 0 <= min_thrust <= max_thrust <= 1",
            ));
        }
        for (name, v) in [
            ("body_roll_rate", p),
            ("body_pitch_rate", q),
            ("body_yaw_rate", r),
            ("thrust", thrust),
        ] {
            if !v.is_finite() {
                return Err(eerr(M, name, v, "must be finite"));
            }
        }
        Ok(RateThrustCommand {
            rates: [
                p.clamp(-l.max_roll_pitch_rate, l.max_roll_pitch_rate),
                q.clamp(-l.max_roll_pitch_rate, l.max_roll_pitch_rate),
                r.clamp(-l.max_yaw_rate, l.max_yaw_rate),
            ],
            thrust: thrust.clamp(l.min_thrust, l.max_thrust),
        })
    }

    /// Body rates p, q, r (FRD), rad/s, after clamping.
    pub fn rates(&self) -> [f64; 3] {
        self.rates
    }

    /// Normalised thrust in [0, 1], after clamping.
    pub fn thrust(&self) -> f64 {
        self.thrust
    }

    /// The SET_ATTITUDE_TARGET message: type_mask = 128 (ATTITUDE_IGNORE) explicitly, so the
    /// three body rates and the thrust are used; q = identity; thrust_body = 0.
    pub fn to_message(&self, target: Target, time_boot_ms: u32) -> MavMessage {
        MavMessage::SET_ATTITUDE_TARGET(apm::SET_ATTITUDE_TARGET_DATA {
            time_boot_ms,
            q: [1.0, 0.0, 0.0, 0.0],
            body_roll_rate: self.rates[0] as f32,
            body_pitch_rate: self.rates[1] as f32,
            body_yaw_rate: self.rates[2] as f32,
            thrust: self.thrust as f32,
            target_system: target.system,
            target_component: target.component,
            type_mask: AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE,
            thrust_body: [0.0; 3],
        })
    }
}

/// A SET_ATTITUDE_TARGET as the vehicle sees it (for the SITL and for replay).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeTargetInfo {
    /// Sender system id.
    pub sysid: u8,
    /// Addressed system.
    pub target_system: u8,
    /// Addressed component.
    pub target_component: u8,
    /// Sender time, ms.
    pub time_boot_ms: u32,
    /// Raw type_mask bits.
    pub type_mask: u8,
    /// Body rates p, q, r (FRD), rad/s.
    pub rates: [f64; 3],
    /// Normalised thrust, [0, 1].
    pub thrust: f64,
}

/// Decode a received SET_ATTITUDE_TARGET carrying rates and thrust. Rejects non-finite or
/// out-of-range rates, thrust outside [0, 1], and type masks other than ATTITUDE_IGNORE
/// (128; the only one we ever send or obey).
pub fn decode_attitude_target(
    header: &MavHeader,
    d: &apm::SET_ATTITUDE_TARGET_DATA,
) -> Result<AttitudeTargetInfo, DecodeError> {
    const M: &str = "SET_ATTITUDE_TARGET";
    let mask = d.type_mask.bits();
    if mask != AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE.bits() {
        return Err(derr(
            M,
            "type_mask",
            mask,
            "must be 128 (ATTITUDE_IGNORE: rates and thrust)",
        ));
    }
    let rates = rx3(
        M,
        ["body_roll_rate", "body_pitch_rate", "body_yaw_rate"],
        [d.body_roll_rate, d.body_pitch_rate, d.body_yaw_rate],
        MAX_RATE_RAD_S,
    )?;
    let thrust = rx(M, "thrust", d.thrust, 1.0)?;
    if thrust < 0.0 {
        return Err(derr(M, "thrust", d.thrust, "must be within [0, 1]"));
    }
    Ok(AttitudeTargetInfo {
        sysid: header.system_id as u8,
        target_system: d.target_system,
        target_component: d.target_component,
        time_boot_ms: d.time_boot_ms,
        type_mask: mask,
        rates,
        thrust,
    })
}

/// Our GCS heartbeat: MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, state ACTIVE.
pub fn gcs_heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(apm::HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_GCS,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

/// COMMAND_LONG with the seven params (all must be finite; NaN is MAVLink's "unchanged"
/// marker for some commands but we never send it).
pub fn command_long(
    target: Target,
    command: MavCmd,
    params: [f64; 7],
    confirmation: u8,
) -> Result<MavMessage, EncodeError> {
    const M: &str = "COMMAND_LONG";
    let mut p = [0f32; 7];
    for i in 0..7 {
        p[i] = tx(M, &format!("param{}", i + 1), params[i], f32::MAX as f64)?;
    }
    Ok(MavMessage::COMMAND_LONG(apm::COMMAND_LONG_DATA {
        param1: p[0],
        param2: p[1],
        param3: p[2],
        param4: p[3],
        param5: p[4],
        param6: p[5],
        param7: p[6],
        command,
        target_system: target.system,
        target_component: target.component,
        confirmation,
    }))
}

/// COMMAND_LONG from params that are finite by construction (converted from integers or
/// literals by the helpers below), so no validation step can fail.
fn command_long_ok(target: Target, command: MavCmd, p: [f32; 7]) -> MavMessage {
    MavMessage::COMMAND_LONG(apm::COMMAND_LONG_DATA {
        param1: p[0],
        param2: p[1],
        param3: p[2],
        param4: p[3],
        param5: p[4],
        param6: p[5],
        param7: p[6],
        command,
        target_system: target.system,
        target_component: target.component,
        confirmation: 0,
    })
}

/// MAV_CMD_COMPONENT_ARM_DISARM: param1 = 1 arm, 0 disarm.
pub fn arm_disarm(target: Target, arm: bool) -> MavMessage {
    command_long_ok(
        target,
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [if arm { 1.0 } else { 0.0 }, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    )
}

/// MAV_CMD_DO_SET_MODE for PX4: param1 = 1 (custom mode enabled), param2 = main mode,
/// param3 = sub mode. OFFBOARD is `px4_set_mode(t, PX4_MAIN_MODE_OFFBOARD, 0)`.
pub fn px4_set_mode(target: Target, main_mode: u8, sub_mode: u8) -> MavMessage {
    command_long_ok(
        target,
        MavCmd::MAV_CMD_DO_SET_MODE,
        [
            MODE_FLAG_CUSTOM as f32,
            main_mode as f32,
            sub_mode as f32,
            0.0,
            0.0,
            0.0,
            0.0,
        ],
    )
}

/// MAV_CMD_DO_SET_MODE for ArduPilot: param1 = 1 (custom), param2 = mode number
/// (e.g. [`COPTER_MODE_GUIDED_NOGPS`]).
pub fn ardupilot_set_mode(target: Target, mode: u32) -> MavMessage {
    command_long_ok(
        target,
        MavCmd::MAV_CMD_DO_SET_MODE,
        [
            MODE_FLAG_CUSTOM as f32,
            mode as f32,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
        ],
    )
}

/// MAV_CMD_SET_MESSAGE_INTERVAL: param1 = message id, param2 = interval in µs (−1 disables,
/// 0 restores the default).
pub fn set_message_interval(target: Target, message_id: u32, interval_us: i64) -> MavMessage {
    command_long_ok(
        target,
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        [
            message_id as f32,
            interval_us as f32,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
        ],
    )
}

/// MAV_CMD_REQUEST_MESSAGE: param1 = message id.
pub fn request_message(target: Target, message_id: u32) -> MavMessage {
    command_long_ok(
        target,
        MavCmd::MAV_CMD_REQUEST_MESSAGE,
        [message_id as f32, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    )
}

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

/// PARAM_REQUEST_READ by name (param_index = −1).
pub fn param_request_read(target: Target, name: &str) -> Result<MavMessage, EncodeError> {
    Ok(MavMessage::PARAM_REQUEST_READ(
        apm::PARAM_REQUEST_READ_DATA {
            param_index: -1,
            target_system: target.system,
            target_component: target.component,
            param_id: char_array::<16>("PARAM_REQUEST_READ", "param_id", name)?,
        },
    ))
}

/// NAMED_VALUE_FLOAT for plotting in QGroundControl / MAVExplorer (name ≤ 10 chars).
pub fn named_value_float(
    time_boot_ms: u32,
    name: &str,
    value: f64,
) -> Result<MavMessage, EncodeError> {
    const M: &str = "NAMED_VALUE_FLOAT";
    Ok(MavMessage::NAMED_VALUE_FLOAT(apm::NAMED_VALUE_FLOAT_DATA {
        time_boot_ms,
        value: tx(M, "value", value, f32::MAX as f64)?,
        name: char_array::<10>(M, "name", name)?,
    }))
}

/// A pose to forward to the autopilot (external vision / mocap).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseOut {
    /// Sample time, µs (when the pose was true).
    pub time_usec: u64,
    /// Position NED, m.
    pub position_ned: [f64; 3],
    /// Attitude `[w, x, y, z]`, FRD body → NED.
    pub q: [f64; 4],
    /// Velocity NED, m/s, if known (sent as NaN = unknown otherwise).
    pub velocity_ned: Option<[f64; 3]>,
    /// Reset counter.
    pub reset_counter: u8,
}

/// ODOMETRY for PX4's EKF2 (frame LOCAL_NED, velocity in LOCAL_NED, estimator MOCAP).
/// Covariances are NaN in their first element, which MAVLink defines as "unknown"; rates
/// and, when absent, velocities are NaN ("unknown") likewise — the only NaNs we ever send,
/// as the spec requires.
pub fn odometry(p: &PoseOut) -> Result<MavMessage, EncodeError> {
    const M: &str = "ODOMETRY";
    let pos = tx3(M, ["x", "y", "z"], p.position_ned, MAX_POSITION_M)?;
    let q = tx_quat(M, p.q)?;
    let vel = match p.velocity_ned {
        Some(v) => tx3(M, ["vx", "vy", "vz"], v, MAX_SPEED_M_S)?,
        None => [f32::NAN; 3],
    };
    let mut cov = [0f32; 21];
    cov[0] = f32::NAN;
    Ok(MavMessage::ODOMETRY(apm::ODOMETRY_DATA {
        time_usec: p.time_usec,
        x: pos[0],
        y: pos[1],
        z: pos[2],
        q,
        vx: vel[0],
        vy: vel[1],
        vz: vel[2],
        rollspeed: f32::NAN,
        pitchspeed: f32::NAN,
        yawspeed: f32::NAN,
        pose_covariance: cov,
        velocity_covariance: cov,
        frame_id: MavFrame::MAV_FRAME_LOCAL_NED,
        child_frame_id: MavFrame::MAV_FRAME_LOCAL_NED,
        reset_counter: p.reset_counter,
        estimator_type: MavEstimatorType::MAV_ESTIMATOR_TYPE_MOCAP,
        quality: 100,
    }))
}

/// VISION_POSITION_ESTIMATE (local NED, ZYX Euler angles), for autopilots that prefer it.
pub fn vision_position_estimate(p: &PoseOut) -> Result<MavMessage, EncodeError> {
    const M: &str = "VISION_POSITION_ESTIMATE";
    let pos = tx3(M, ["x", "y", "z"], p.position_ned, MAX_POSITION_M)?;
    tx_quat(M, p.q)?; // validation only: the angles come from the f64 quaternion
    let n = p.q.iter().map(|v| v * v).sum::<f64>().sqrt();
    let (roll, pitch, yaw) = euler_from_quat(p.q.map(|v| v / n));
    let mut cov = [0f32; 21];
    cov[0] = f32::NAN;
    Ok(MavMessage::VISION_POSITION_ESTIMATE(
        apm::VISION_POSITION_ESTIMATE_DATA {
            usec: p.time_usec,
            x: pos[0],
            y: pos[1],
            z: pos[2],
            roll: roll as f32,
            pitch: pitch as f32,
            yaw: yaw as f32,
            covariance: cov,
            reset_counter: p.reset_counter,
        },
    ))
}

/// Our reference point, published as POSITION_TARGET_LOCAL_NED (frame LOCAL_NED) so that
/// QGroundControl and `slung replay` see it. Position m, velocity m/s, acceleration m/s²,
/// all NED; yaw rad. Yaw rate is marked ignored.
pub fn position_target_local_ned(
    time_boot_ms: u32,
    position: [f64; 3],
    velocity: [f64; 3],
    acceleration: [f64; 3],
    yaw: f64,
) -> Result<MavMessage, EncodeError> {
    const M: &str = "POSITION_TARGET_LOCAL_NED";
    let p = tx3(M, ["x", "y", "z"], position, MAX_POSITION_M)?;
    let v = tx3(M, ["vx", "vy", "vz"], velocity, MAX_SPEED_M_S)?;
    let a = tx3(M, ["afx", "afy", "afz"], acceleration, 1.0e4)?;
    let yaw = tx(M, "yaw", yaw, 2.0 * std::f64::consts::PI + 1e-3)?;
    Ok(MavMessage::POSITION_TARGET_LOCAL_NED(
        apm::POSITION_TARGET_LOCAL_NED_DATA {
            time_boot_ms,
            x: p[0],
            y: p[1],
            z: p[2],
            vx: v[0],
            vy: v[1],
            vz: v[2],
            afx: a[0],
            afy: a[1],
            afz: a[2],
            yaw,
            yaw_rate: 0.0,
            type_mask: PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE,
            coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
        },
    ))
}

/// Decoded POSITION_TARGET_LOCAL_NED (our published reference, read back by replay).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PositionTargetInfo {
    /// Sender time, ms.
    pub time_boot_ms: u32,
    /// Position NED, m.
    pub position_ned: [f64; 3],
    /// Velocity NED, m/s.
    pub velocity_ned: [f64; 3],
    /// Acceleration NED, m/s².
    pub acceleration_ned: [f64; 3],
    /// Yaw, rad.
    pub yaw: f64,
}

/// Validate a POSITION_TARGET_LOCAL_NED (all fields must be finite).
pub fn decode_position_target(
    d: &apm::POSITION_TARGET_LOCAL_NED_DATA,
) -> Result<PositionTargetInfo, DecodeError> {
    const M: &str = "POSITION_TARGET_LOCAL_NED";
    Ok(PositionTargetInfo {
        time_boot_ms: d.time_boot_ms,
        position_ned: rx3(M, ["x", "y", "z"], [d.x, d.y, d.z], MAX_POSITION_M)?,
        velocity_ned: rx3(M, ["vx", "vy", "vz"], [d.vx, d.vy, d.vz], MAX_SPEED_M_S)?,
        acceleration_ned: rx3(M, ["afx", "afy", "afz"], [d.afx, d.afy, d.afz], 1.0e4)?,
        yaw: rx(M, "yaw", d.yaw, 2.0 * std::f64::consts::PI + 1e-3)?,
    })
}

/// What a SET_POSITION_TARGET_LOCAL_NED asks for (frame LOCAL_NED): a position or a
/// velocity, never both (the two ArduCopter GUIDED targets a hold needs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LocalTarget {
    /// Position NED, m.
    Position([f64; 3]),
    /// Velocity NED, m/s.
    Velocity([f64; 3]),
}

/// type_mask bits of SET_POSITION_TARGET_LOCAL_NED.
const PT_POS_IGNORE: u16 = 0b111;
const PT_VEL_IGNORE: u16 = 0b111 << 3;
const PT_ACC_IGNORE: u16 = 0b111 << 6;
const PT_FORCE_SET: u16 = 1 << 9;
const PT_YAW_IGNORE: u16 = 1 << 10;
const PT_YAW_RATE_IGNORE: u16 = 1 << 11;

/// A position target to send: SET_POSITION_TARGET_LOCAL_NED in LOCAL_NED with a position
/// or a velocity (the other fields and the acceleration marked ignored and sent as 0), and
/// a heading `yaw` [rad] or none (yaw ignored). Yaw rate is always ignored.
pub fn set_position_target_local_ned(
    target: Target,
    time_boot_ms: u32,
    what: LocalTarget,
    yaw: Option<f64>,
) -> Result<MavMessage, EncodeError> {
    const M: &str = "SET_POSITION_TARGET_LOCAL_NED";
    let (p, v, mut mask) = match what {
        LocalTarget::Position(p) => (
            tx3(M, ["x", "y", "z"], p, MAX_POSITION_M)?,
            [0.0; 3],
            PT_VEL_IGNORE,
        ),
        LocalTarget::Velocity(v) => (
            [0.0; 3],
            tx3(M, ["vx", "vy", "vz"], v, MAX_SPEED_M_S)?,
            PT_POS_IGNORE,
        ),
    };
    mask |= PT_ACC_IGNORE | PT_YAW_RATE_IGNORE;
    let yaw = match yaw {
        Some(y) => tx(M, "yaw", y, 2.0 * std::f64::consts::PI + 1e-3)?,
        None => {
            mask |= PT_YAW_IGNORE;
            0.0
        }
    };
    Ok(MavMessage::SET_POSITION_TARGET_LOCAL_NED(
        apm::SET_POSITION_TARGET_LOCAL_NED_DATA {
            time_boot_ms,
            x: p[0],
            y: p[1],
            z: p[2],
            vx: v[0],
            vy: v[1],
            vz: v[2],
            afx: 0.0,
            afy: 0.0,
            afz: 0.0,
            yaw,
            yaw_rate: 0.0,
            target_system: target.system,
            target_component: target.component,
            coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
            type_mask: PositionTargetTypemask::from_bits_truncate(mask),
        },
    ))
}

/// A SET_POSITION_TARGET_LOCAL_NED as the vehicle sees it (for the SITL's GUIDED).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SetPositionTargetInfo {
    /// Sender system id.
    pub sysid: u8,
    /// Addressed system.
    pub target_system: u8,
    /// Addressed component.
    pub target_component: u8,
    /// Sender time, ms.
    pub time_boot_ms: u32,
    /// The position or velocity asked for (NED).
    pub target: LocalTarget,
    /// Heading, rad, if not ignored.
    pub yaw: Option<f64>,
}

/// Decode a received SET_POSITION_TARGET_LOCAL_NED. Accepts frame LOCAL_NED with either
/// all of the position or all of the velocity used (not both), acceleration, force and yaw
/// rate ignored; the fields used must be finite and in range (a NaN is refused); the
/// ignored ones are not read.
pub fn decode_set_position_target(
    header: &MavHeader,
    d: &apm::SET_POSITION_TARGET_LOCAL_NED_DATA,
) -> Result<SetPositionTargetInfo, DecodeError> {
    const M: &str = "SET_POSITION_TARGET_LOCAL_NED";
    if d.coordinate_frame != MavFrame::MAV_FRAME_LOCAL_NED {
        return Err(derr(
            M,
            "coordinate_frame",
            d.coordinate_frame,
            "must be MAV_FRAME_LOCAL_NED (1)",
        ));
    }
    let mask = d.type_mask.bits();
    let need = PT_ACC_IGNORE | PT_YAW_RATE_IGNORE;
    let pos = mask & PT_POS_IGNORE;
    let vel = mask & PT_VEL_IGNORE;
    let ok = mask & need == need
        && mask & PT_FORCE_SET == 0
        && matches!((pos, vel), (0, PT_VEL_IGNORE) | (PT_POS_IGNORE, 0));
    if !ok {
        return Err(derr(
            M,
            "type_mask",
            mask,
            "must use all of the position or all of the velocity (not both), acceleration, force and yaw rate ignored",
        ));
    }
    let target = if pos == 0 {
        LocalTarget::Position(rx3(M, ["x", "y", "z"], [d.x, d.y, d.z], MAX_POSITION_M)?)
    } else {
        LocalTarget::Velocity(rx3(
            M,
            ["vx", "vy", "vz"],
            [d.vx, d.vy, d.vz],
            MAX_SPEED_M_S,
        )?)
    };
    let yaw = if mask & PT_YAW_IGNORE == 0 {
        Some(rx(M, "yaw", d.yaw, 2.0 * std::f64::consts::PI + 1e-3)?)
    } else {
        None
    };
    Ok(SetPositionTargetInfo {
        sysid: header.system_id.min(255) as u8,
        target_system: d.target_system,
        target_component: d.target_component,
        time_boot_ms: d.time_boot_ms,
        target,
        yaw,
    })
}

/// ATT_POS_MOCAP: time µs, quaternion `[w, x, y, z]` (FRD body → NED), position NED m.
/// Covariance NaN in its first element ("unknown").
pub fn att_pos_mocap(
    time_usec: u64,
    q: [f64; 4],
    position_ned: [f64; 3],
) -> Result<MavMessage, EncodeError> {
    const M: &str = "ATT_POS_MOCAP";
    let p = tx3(M, ["x", "y", "z"], position_ned, MAX_POSITION_M)?;
    let q = tx_quat(M, q)?;
    let mut covariance = [0f32; 21];
    covariance[0] = f32::NAN;
    Ok(MavMessage::ATT_POS_MOCAP(apm::ATT_POS_MOCAP_DATA {
        time_usec,
        q,
        x: p[0],
        y: p[1],
        z: p[2],
        covariance,
    }))
}

// ---------------------------------------------------------------------------------------
// Encoders: what a (simulated) autopilot sends.
// ---------------------------------------------------------------------------------------

/// State an autopilot reports in its HEARTBEAT.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AutopilotStatus {
    /// Autopilot family to impersonate.
    pub autopilot: AutopilotKind,
    /// Vehicle type.
    pub vehicle_type: MavType,
    /// Armed flag (base_mode bit 7).
    pub armed: bool,
    /// custom_mode (PX4 packed main/sub, ArduPilot mode number).
    pub custom_mode: u32,
    /// System state.
    pub system_status: MavState,
}

/// Autopilot HEARTBEAT: base_mode = CUSTOM_MODE_ENABLED (+ SAFETY_ARMED when armed).
pub fn autopilot_heartbeat(s: &AutopilotStatus) -> MavMessage {
    let mut base = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
    if s.armed {
        base |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
    }
    MavMessage::HEARTBEAT(apm::HEARTBEAT_DATA {
        custom_mode: s.custom_mode,
        mavtype: s.vehicle_type,
        autopilot: s.autopilot.to_mav(),
        base_mode: base,
        system_status: s.system_status,
        mavlink_version: 3,
    })
}

/// COMMAND_ACK addressed to `target`.
pub fn command_ack(command: MavCmd, result: MavResult, target: Target) -> MavMessage {
    MavMessage::COMMAND_ACK(apm::COMMAND_ACK_DATA {
        command,
        result,
        progress: 0,
        result_param2: 0,
        target_system: target.system,
        target_component: target.component,
    })
}

/// ATTITUDE: ZYX Euler angles (rad) and FRD body rates (rad/s).
pub fn attitude(
    time_boot_ms: u32,
    euler: [f64; 3],
    body_rates: [f64; 3],
) -> Result<MavMessage, EncodeError> {
    const M: &str = "ATTITUDE";
    let e = [
        tx(M, "roll", euler[0], std::f64::consts::PI + 1e-3)?,
        tx(M, "pitch", euler[1], std::f64::consts::FRAC_PI_2 + 1e-3)?,
        tx(M, "yaw", euler[2], 2.0 * std::f64::consts::PI + 1e-3)?,
    ];
    let w = tx3(
        M,
        ["rollspeed", "pitchspeed", "yawspeed"],
        body_rates,
        MAX_RATE_RAD_S,
    )?;
    Ok(MavMessage::ATTITUDE(apm::ATTITUDE_DATA {
        time_boot_ms,
        roll: e[0],
        pitch: e[1],
        yaw: e[2],
        rollspeed: w[0],
        pitchspeed: w[1],
        yawspeed: w[2],
    }))
}

/// LOCAL_POSITION_NED: position m and velocity m/s, NED.
pub fn local_position_ned(
    time_boot_ms: u32,
    position: [f64; 3],
    velocity: [f64; 3],
) -> Result<MavMessage, EncodeError> {
    const M: &str = "LOCAL_POSITION_NED";
    let p = tx3(M, ["x", "y", "z"], position, MAX_POSITION_M)?;
    let v = tx3(M, ["vx", "vy", "vz"], velocity, MAX_SPEED_M_S)?;
    Ok(MavMessage::LOCAL_POSITION_NED(
        apm::LOCAL_POSITION_NED_DATA {
            time_boot_ms,
            x: p[0],
            y: p[1],
            z: p[2],
            vx: v[0],
            vy: v[1],
            vz: v[2],
        },
    ))
}

/// SYS_STATUS with battery voltage (V), current (A) and remaining (%, or −1 unknown).
/// Sensors present/enabled/healthy: gyro, accel, attitude and rate control, motors.
pub fn sys_status(
    voltage_v: f64,
    current_a: f64,
    remaining_pct: i8,
) -> Result<MavMessage, EncodeError> {
    const M: &str = "SYS_STATUS";
    let mv = tx(M, "voltage_battery", voltage_v, 65.0)?;
    let ca = tx(M, "current_battery", current_a, 327.0)?;
    if mv < 0.0 {
        return Err(eerr(M, "voltage_battery", voltage_v, "must be >= 0"));
    }
    let sensors = MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_GYRO
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_ACCEL
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS;
    Ok(MavMessage::SYS_STATUS(apm::SYS_STATUS_DATA {
        onboard_control_sensors_present: sensors,
        onboard_control_sensors_enabled: sensors,
        onboard_control_sensors_health: sensors,
        load: 0,
        voltage_battery: (mv as f64 * 1000.0).round() as u16,
        current_battery: (ca as f64 * 100.0).round() as i16,
        drop_rate_comm: 0,
        errors_comm: 0,
        errors_count1: 0,
        errors_count2: 0,
        errors_count3: 0,
        errors_count4: 0,
        battery_remaining: remaining_pct.max(-1),
        onboard_control_sensors_present_extended: MavSysStatusSensorExtended::empty(),
        onboard_control_sensors_enabled_extended: MavSysStatusSensorExtended::empty(),
        onboard_control_sensors_health_extended: MavSysStatusSensorExtended::empty(),
    }))
}

/// PARAM_VALUE (the float is sent as given: C-cast for integer types, as ArduPilot does).
pub fn param_value(
    name: &str,
    value: f32,
    param_type: MavParamType,
    count: u16,
    index: u16,
) -> Result<MavMessage, EncodeError> {
    const M: &str = "PARAM_VALUE";
    if !value.is_finite() {
        return Err(eerr(M, "param_value", value, "must be finite"));
    }
    Ok(MavMessage::PARAM_VALUE(apm::PARAM_VALUE_DATA {
        param_value: value,
        param_count: count,
        param_index: index,
        param_id: char_array::<16>(M, "param_id", name)?,
        param_type,
    }))
}

/// AUTOPILOT_VERSION advertising MAVLink 2, SET_ATTITUDE_TARGET and C-cast params.
pub fn autopilot_version(flight_sw_version: u32, uid: u64) -> MavMessage {
    MavMessage::AUTOPILOT_VERSION(apm::AUTOPILOT_VERSION_DATA {
        capabilities: MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
            | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST,
        uid,
        flight_sw_version,
        middleware_sw_version: 0,
        os_sw_version: 0,
        board_version: 0,
        vendor_id: 0,
        product_id: 0,
        flight_custom_version: [0; 8],
        middleware_custom_version: [0; 8],
        os_custom_version: [0; 8],
        uid2: [0; 18],
    })
}
