//! Encoders for what the controller sends (commands, setpoints, parameters, telemetry,
//! mocap forwarding as ODOMETRY or VISION_POSITION_ESTIMATE), and the validated decoders of
//! its setpoints for the simulated autopilot. Frames and units as in [`super`].

use super::*;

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
    Ok(command_long_data(target, command, p, confirmation))
}

/// COMMAND_LONG from params that are finite by construction (converted from integers or
/// literals by the helpers below), so no validation step can fail.
fn command_long_ok(target: Target, command: MavCmd, p: [f32; 7]) -> MavMessage {
    command_long_data(target, command, p, 0)
}

fn command_long_data(target: Target, command: MavCmd, p: [f32; 7], confirmation: u8) -> MavMessage {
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
        confirmation,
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

/// ODOMETRY for PX4's EKF2 (frame LOCAL_NED, velocity in LOCAL_NED, estimator VISION).
/// The estimator type matters: PX4 v1.15's MAVLink receiver hands ODOMETRY to EKF2's
/// external-vision input only for UNKNOWN, NAIVE, VISION and VIO (`mavlink_receiver.cpp`);
/// MOCAP goes to a topic EKF2 never reads, so a mocap pose sent as MOCAP is silently not
/// fused. ArduPilot's visual odometry takes any type. Covariances are NaN in their first
/// element, which MAVLink defines as "unknown"; rates and, when absent, velocities are NaN
/// ("unknown") likewise — the only NaNs we ever send, as the spec requires.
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
        estimator_type: MavEstimatorType::MAV_ESTIMATOR_TYPE_VISION,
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
