//! Encoders for what a (simulated) autopilot sends: HEARTBEAT, COMMAND_ACK, ATTITUDE,
//! LOCAL_POSITION_NED, SYS_STATUS, PARAM_VALUE, AUTOPILOT_VERSION, HIGHRES_IMU and
//! SCALED_IMU. Frames and units as in
//! [`super`].

use super::*;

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

/// HIGHRES_IMU as PX4 sends it, with the accelerometer only: the specific force, FRD body
/// [m/s²] (gyro, magnetometer and pressure fields 0 and not flagged as updated).
pub fn highres_imu(time_usec: u64, specific_force: [f64; 3]) -> Result<MavMessage, EncodeError> {
    use apm::HighresImuUpdatedFlags as F;
    let a = tx3(
        "HIGHRES_IMU",
        ["xacc", "yacc", "zacc"],
        specific_force,
        MAX_ACCEL_M_S2,
    )?;
    Ok(MavMessage::HIGHRES_IMU(apm::HIGHRES_IMU_DATA {
        time_usec,
        xacc: a[0],
        yacc: a[1],
        zacc: a[2],
        fields_updated: F::HIGHRES_IMU_UPDATED_XACC
            | F::HIGHRES_IMU_UPDATED_YACC
            | F::HIGHRES_IMU_UPDATED_ZACC,
        ..apm::HIGHRES_IMU_DATA::DEFAULT
    }))
}

/// SCALED_IMU as ArduPilot sends it, with the accelerometer only: the specific force, FRD
/// body [m/s²], sent in mG (rounded; the rest 0).
pub fn scaled_imu(time_boot_ms: u32, specific_force: [f64; 3]) -> Result<MavMessage, EncodeError> {
    const M: &str = "SCALED_IMU";
    let mut mg = [0i16; 3];
    for ((out, v), name) in mg
        .iter_mut()
        .zip(specific_force)
        .zip(["xacc", "yacc", "zacc"])
    {
        // The shared check (finite, within ±16 g); the value is scaled from the f64.
        tx(M, name, v, MAX_ACCEL_M_S2)?;
        *out = (v / MILLI_G_M_S2).round() as i16;
    }
    Ok(MavMessage::SCALED_IMU(apm::SCALED_IMU_DATA {
        time_boot_ms,
        xacc: mg[0],
        yacc: mg[1],
        zacc: mg[2],
        ..apm::SCALED_IMU_DATA::DEFAULT
    }))
}
