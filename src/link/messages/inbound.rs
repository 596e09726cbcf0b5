//! Validated decoding of what we receive into plain structs (SI units, documented frames):
//! HEARTBEAT, COMMAND_ACK, mocap poses, ODOMETRY, VISION_POSITION_ESTIMATE,
//! LOCAL_POSITION_NED, ATTITUDE, PARAM_VALUE, HIGHRES_IMU and SCALED_IMU. Frames and units as in [`super`].

use super::*;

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
    /// STATUSTEXT: one chunk of the sender's words.
    StatusText(StatusTextChunk),
    /// SYS_STATUS: the pre-arm check's bits.
    SysStatus(SysStatusInfo),
    /// GLOBAL_POSITION_INT: a geodetic position (a payload's own telemetry).
    GlobalPosition(GlobalPositionInt),
    /// GPS_GLOBAL_ORIGIN or HOME_POSITION: where the sender's local NED frame is.
    GlobalOrigin(GlobalOrigin),
    /// HIGHRES_IMU or SCALED_IMU: the autopilot's accelerometer.
    Imu(ImuReading),
}

/// The autopilot's accelerometer, from HIGHRES_IMU (PX4; m/s², its boot time in µs) or
/// SCALED_IMU (ArduPilot; mG, its boot time in ms), validated.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuReading {
    pub sysid: u8,
    /// The sender's boot time [µs] (SCALED_IMU's ms × 1000).
    pub time_usec: u64,
    /// Specific force (acceleration minus gravity), FRD body [m/s²]: (0, 0, −9.81) at rest,
    /// level.
    pub specific_force_frd: [f64; 3],
}

/// GLOBAL_POSITION_INT, validated: a geodetic position and its NED velocity.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GlobalPositionInt {
    pub sysid: u8,
    pub compid: u8,
    /// The sender's boot time [ms].
    pub time_boot_ms: u32,
    /// Latitude [deg] (sent in 1e-7°, within ±90°).
    pub lat_deg: f64,
    /// Longitude [deg] (sent in 1e-7°, within ±180°).
    pub lon_deg: f64,
    /// Altitude above mean sea level [m] (sent in mm).
    pub alt_m: f64,
    /// Velocity north, east, down [m/s] (sent in cm/s).
    pub velocity_ned: [f64; 3],
}

/// Where a sender's local NED frame lies: GPS_GLOBAL_ORIGIN (its EKF origin) or
/// HOME_POSITION (home, and home's position in that frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GlobalOrigin {
    pub sysid: u8,
    /// Latitude [deg], longitude [deg], altitude above mean sea level [m] of the point.
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub alt_m: f64,
    /// `None`: the point is the frame's origin (GPS_GLOBAL_ORIGIN); `Some`: it is home,
    /// at this NED position in the frame (HOME_POSITION's x, y, z) [m].
    pub home_ned: Option<[f64; 3]>,
}

/// GPS_GLOBAL_ORIGIN's or HOME_POSITION's point (latitude, longitude in 1e-7°, altitude
/// in mm) and, for HOME_POSITION, home's local position `home` [m].
fn rx_origin(
    message: &'static str,
    sysid: u8,
    [lat, lon, alt]: [i32; 3],
    home: Option<[f32; 3]>,
) -> Result<GlobalOrigin, DecodeError> {
    let (lat_deg, lon_deg) = rx_lat_lon(message, ["latitude", "longitude"], lat, lon)?;
    Ok(GlobalOrigin {
        sysid,
        lat_deg,
        lon_deg,
        alt_m: f64::from(alt) * 1e-3,
        home_ned: match home {
            Some(h) => Some(rx3(message, ["x", "y", "z"], h, MAX_POSITION_M)?),
            None => None,
        },
    })
}

/// Latitude and longitude in 1e-7° to degrees, within ±90° and ±180°.
fn rx_lat_lon(
    message: &'static str,
    names: [&str; 2],
    lat: i32,
    lon: i32,
) -> Result<(f64, f64), DecodeError> {
    if lat.unsigned_abs() > 900_000_000 {
        return Err(derr(
            message,
            names[0],
            lat,
            "must be within ±90° (±900000000 in 1e-7°)",
        ));
    }
    if lon.unsigned_abs() > 1_800_000_000 {
        return Err(derr(
            message,
            names[1],
            lon,
            "must be within ±180° (±1800000000 in 1e-7°)",
        ));
    }
    Ok((f64::from(lat) * 1e-7, f64::from(lon) * 1e-7))
}

/// One STATUSTEXT chunk (MAVLink 2 long statustext: chunks with the same non-zero `id`
/// form one text, `chunk_seq` from 0; `id` 0 is a text of its own).
#[derive(Debug, Clone, PartialEq)]
pub struct StatusTextChunk {
    pub sysid: u8,
    pub compid: u8,
    /// MAV_SEVERITY: 0 emergency … 4 warning … 7 debug.
    pub severity: u8,
    /// The chunk's bytes up to its first NUL, at most 50 (chunks split bytes, not
    /// characters; [`super::TextAssembler`] joins them).
    pub bytes: Vec<u8>,
    pub id: u16,
    pub chunk_seq: u8,
}

/// SYS_STATUS, the part slung reads: the pre-arm check (`MAV_SYS_STATUS_PREARM_CHECK`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SysStatusInfo {
    pub sysid: u8,
    /// The pre-arm check is reported (its bit in `onboard_control_sensors_present`).
    pub prearm_present: bool,
    /// Its bit in `onboard_control_sensors_health`: the checks pass.
    pub prearm_healthy: bool,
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
        MavMessage::STATUSTEXT(d) => {
            let raw: &[u8] = &d.text[..];
            let end = raw.iter().position(|&b| b == 0).unwrap_or(raw.len());
            Inbound::StatusText(StatusTextChunk {
                sysid,
                compid,
                severity: d.severity as u8,
                bytes: raw[..end].to_vec(),
                id: d.id,
                chunk_seq: d.chunk_seq,
            })
        }
        MavMessage::SYS_STATUS(d) => {
            let bit = MavSysStatusSensor::MAV_SYS_STATUS_PREARM_CHECK;
            Inbound::SysStatus(SysStatusInfo {
                sysid,
                prearm_present: d.onboard_control_sensors_present.contains(bit),
                prearm_healthy: d.onboard_control_sensors_health.contains(bit),
            })
        }
        MavMessage::GLOBAL_POSITION_INT(d) => {
            const M: &str = "GLOBAL_POSITION_INT";
            let (lat_deg, lon_deg) = rx_lat_lon(M, ["lat", "lon"], d.lat, d.lon)?;
            Inbound::GlobalPosition(GlobalPositionInt {
                sysid,
                compid,
                time_boot_ms: d.time_boot_ms,
                lat_deg,
                lon_deg,
                alt_m: f64::from(d.alt) * 1e-3,
                velocity_ned: [d.vx, d.vy, d.vz].map(|v| f64::from(v) * 1e-2),
            })
        }
        MavMessage::GPS_GLOBAL_ORIGIN(d) => Inbound::GlobalOrigin(rx_origin(
            "GPS_GLOBAL_ORIGIN",
            sysid,
            [d.latitude, d.longitude, d.altitude],
            None,
        )?),
        MavMessage::HOME_POSITION(d) => Inbound::GlobalOrigin(rx_origin(
            "HOME_POSITION",
            sysid,
            [d.latitude, d.longitude, d.altitude],
            Some([d.x, d.y, d.z]),
        )?),
        MavMessage::HIGHRES_IMU(d) => {
            use mavlink::dialects::ardupilotmega::HighresImuUpdatedFlags as F;
            let acc = F::HIGHRES_IMU_UPDATED_XACC
                | F::HIGHRES_IMU_UPDATED_YACC
                | F::HIGHRES_IMU_UPDATED_ZACC;
            if !d.fields_updated.contains(acc) {
                // Not a new accelerometer reading.
                return Ok(None);
            }
            Inbound::Imu(ImuReading {
                sysid,
                time_usec: d.time_usec,
                specific_force_frd: rx3(
                    "HIGHRES_IMU",
                    ["xacc", "yacc", "zacc"],
                    [d.xacc, d.yacc, d.zacc],
                    MAX_ACCEL_M_S2,
                )?,
            })
        }
        MavMessage::SCALED_IMU(d) => {
            // i16 mG is within ±32.8 g: the shared check takes the range (the value is kept
            // in f64).
            let f = [d.xacc, d.yacc, d.zacc].map(|v| f64::from(v) * MILLI_G_M_S2);
            for (v, name) in f.iter().zip(["xacc", "yacc", "zacc"]) {
                rx("SCALED_IMU", name, *v as f32, MAX_ACCEL_M_S2)?;
            }
            Inbound::Imu(ImuReading {
                sysid,
                time_usec: u64::from(d.time_boot_ms) * 1000,
                specific_force_frd: f,
            })
        }
        _ => return Ok(None),
    }))
}
