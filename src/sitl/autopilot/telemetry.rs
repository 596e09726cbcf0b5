//! Telemetry streams: their default rates per personality, SET_MESSAGE_INTERVAL and
//! (ArduPilot) REQUEST_DATA_STREAM, the scheduler, and one sample of each stream stamped
//! with the plant time at which it was true.

use super::modes::Personality;
use super::settings::ResolvedRates;
use super::{Autopilot, Channel, Outgoing};
use crate::link::messages as m;
use crate::sitl::plant::PlantState;
use mavlink::dialects::ardupilotmega::{
    MavEstimatorType, MavFrame, MavMessage, MavState, MavType, ODOMETRY_DATA,
};
use nalgebra::Vector3;

/// Stream ids for scheduling.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Stream {
    Heartbeat,
    SysStatus,
    Attitude,
    LocalPosition,
    Odometry,
    Mocap,
    Imu,
}

pub(super) const STREAMS: [Stream; 7] = [
    Stream::Heartbeat,
    Stream::SysStatus,
    Stream::Attitude,
    Stream::LocalPosition,
    Stream::Odometry,
    Stream::Mocap,
    Stream::Imu,
];

/// ArduPilot's MAV_DATA_STREAM groups (REQUEST_DATA_STREAM's req_stream_id).
pub mod data_stream {
    pub const ALL: u8 = 0;
    pub const RAW_SENSORS: u8 = 1;
    /// SYS_STATUS (and POWER_STATUS, MEMINFO, GPS_RAW_INT, … not simulated).
    pub const EXTENDED_STATUS: u8 = 2;
    pub const RC_CHANNELS: u8 = 3;
    pub const RAW_CONTROLLER: u8 = 4;
    /// LOCAL_POSITION_NED (and GLOBAL_POSITION_INT, not simulated).
    pub const POSITION: u8 = 6;
    /// ATTITUDE (and SIMSTATE, AHRS2, PID_TUNING, not simulated).
    pub const EXTRA1: u8 = 10;
    /// VFR_HUD (not simulated).
    pub const EXTRA2: u8 = 11;
    /// AHRS, SYSTEM_TIME, EKF_STATUS_REPORT, … (not simulated).
    pub const EXTRA3: u8 = 12;
}

impl Stream {
    pub(super) fn from_msg_id(id: u32) -> Option<Self> {
        Some(match id {
            0 => Stream::Heartbeat,
            1 => Stream::SysStatus,
            30 => Stream::Attitude,
            32 => Stream::LocalPosition,
            331 => Stream::Odometry,
            138 => Stream::Mocap,
            // HIGHRES_IMU or SCALED_IMU: the personality's own accelerometer message.
            105 | 26 => Stream::Imu,
            _ => return None,
        })
    }
    pub(super) fn default_hz(self, r: &ResolvedRates) -> f64 {
        match self {
            Stream::Heartbeat => r.heartbeat_hz,
            Stream::SysStatus => r.sys_status_hz,
            Stream::Attitude => r.attitude_hz,
            Stream::LocalPosition => r.local_position_hz,
            Stream::Odometry => r.odometry_hz,
            Stream::Mocap => r.mocap_hz,
            Stream::Imu => r.imu_hz,
        }
    }
    pub(super) fn index(self) -> usize {
        STREAMS.iter().position(|s| *s == self).unwrap_or(0)
    }
    /// The simulated streams in ArduPilot's MAV_DATA_STREAM group `id` (HEARTBEAT,
    /// ODOMETRY and the mocap are in none; unknown groups are empty).
    pub(super) fn in_data_stream(id: u8) -> &'static [Stream] {
        use data_stream as d;
        match id {
            d::ALL => &[Stream::SysStatus, Stream::Attitude, Stream::LocalPosition],
            d::EXTENDED_STATUS => &[Stream::SysStatus],
            d::POSITION => &[Stream::LocalPosition],
            d::EXTRA1 => &[Stream::Attitude],
            _ => &[],
        }
    }
}

/// MAVLink's "covariance unknown": NaN in the first element.
const UNKNOWN_COVARIANCE: [f32; 21] = {
    let mut c = [0.0f32; 21];
    c[0] = f32::NAN;
    c
};

/// Plant time [s] to MAVLink time_usec.
pub fn time_usec(t: f64) -> u64 {
    (t.max(0.0) * 1e6).round() as u64
}

/// Plant time [s] to MAVLink time_boot_ms.
pub fn time_boot_ms(t: f64) -> u32 {
    (t.max(0.0) * 1e3).floor() as u32
}

/// Quaternion (w, x, y, z) of ZYX Euler angles (φ, θ, ψ) [rad], body FRD → NED.
/// (MAVLink's f32 fields; the conversion is [`crate::model::attitude::quaternion_from_euler`].)
pub fn quaternion(phi: f64, theta: f64, psi: f64) -> [f32; 4] {
    crate::model::attitude::quaternion_from_euler(phi, theta, psi).map(|v| v as f32)
}

pub(super) fn wrap_pi(a: f64) -> f64 {
    let mut a = a % std::f64::consts::TAU;
    if a > std::f64::consts::PI {
        a -= std::f64::consts::TAU;
    } else if a < -std::f64::consts::PI {
        a += std::f64::consts::TAU;
    }
    a
}

impl Autopilot {
    /// The current interval of the stream of MAVLink message `msg_id` [s], if on.
    pub fn stream_interval(&self, msg_id: u32) -> Option<f64> {
        Stream::from_msg_id(msg_id).and_then(|s| self.intervals[s.index()])
    }

    pub(super) fn set_interval(&mut self, s: Stream, hz: f64) {
        let i = s.index();
        self.intervals[i] = (hz > 0.0 && hz.is_finite()).then(|| 1.0 / hz.min(1000.0));
        self.next_due[i] = self.t;
    }

    /// SET_MESSAGE_INTERVAL: `us` < 0 off, 0 the default rate, else every `us` µs.
    /// Returns false for a message this SITL does not stream.
    pub(super) fn set_message_interval(&mut self, msg_id: f32, us: f32) -> bool {
        match (msg_id.is_finite(), Stream::from_msg_id(msg_id as u32)) {
            (true, Some(s)) if us.is_finite() => {
                let us = us as f64;
                let hz = if us < 0.0 {
                    0.0
                } else if us == 0.0 {
                    s.default_hz(&self.default_rates)
                } else {
                    1e6 / us
                };
                self.set_interval(s, hz);
                true
            }
            _ => false,
        }
    }

    /// ArduPilot's REQUEST_DATA_STREAM: every simulated message of group `id` at `hz`
    /// (start_stop = 1), or off (start_stop = 0). PX4 ignores it, as PX4 does.
    pub(super) fn request_data_stream(&mut self, id: u8, hz: u16, start_stop: u8) {
        if self.settings.personality != Personality::Ardupilot {
            return;
        }
        let hz = match start_stop {
            0 => 0.0,
            1 => hz as f64,
            _ => return,
        };
        for s in Stream::in_data_stream(id) {
            self.set_interval(*s, hz);
        }
    }

    pub(super) fn telemetry(&mut self, t: f64, state: &PlantState) -> Vec<Outgoing> {
        let mut out = Vec::new();
        for s in STREAMS {
            let i = s.index();
            let Some(iv) = self.intervals[i] else {
                continue;
            };
            if t + 1e-9 >= self.next_due[i] {
                out.extend(self.sample(s, t, state));
                self.next_due[i] += iv;
                if self.next_due[i] <= t {
                    self.next_due[i] = t + iv;
                }
            }
        }
        out
    }

    /// One sample of stream `s`, stamped with plant time `t`.
    pub(super) fn sample(&self, s: Stream, t: f64, st: &PlantState) -> Vec<Outgoing> {
        let ms = time_boot_ms(t);
        let q = quaternion(st.euler.x, st.euler.y, st.euler.z);
        let v = st.v_ned();
        match s {
            Stream::Heartbeat => vec![self.out(self.heartbeat())],
            Stream::SysStatus => m::sys_status(self.settings.battery_voltage, 8.0, 90)
                .ok()
                .map(|msg| self.out(msg))
                .into_iter()
                .collect(),
            Stream::Attitude => m::attitude(
                ms,
                [st.euler.x, st.euler.y, wrap_pi(st.euler.z)],
                [st.rates.x, st.rates.y, st.rates.z],
            )
            .ok()
            .map(|msg| self.out(msg))
            .into_iter()
            .collect(),
            Stream::LocalPosition => {
                m::local_position_ned(ms, [st.r.x, st.r.y, st.r.z], [v.x, v.y, v.z])
                    .ok()
                    .map(|msg| self.out(msg))
                    .into_iter()
                    .collect()
            }
            Stream::Odometry => vec![self.out(MavMessage::ODOMETRY(ODOMETRY_DATA {
                time_usec: time_usec(t),
                x: st.r.x as f32,
                y: st.r.y as f32,
                z: st.r.z as f32,
                q,
                vx: st.v_body.x as f32,
                vy: st.v_body.y as f32,
                vz: st.v_body.z as f32,
                rollspeed: st.rates.x as f32,
                pitchspeed: st.rates.y as f32,
                yawspeed: st.rates.z as f32,
                pose_covariance: UNKNOWN_COVARIANCE,
                velocity_covariance: UNKNOWN_COVARIANCE,
                frame_id: MavFrame::MAV_FRAME_LOCAL_NED,
                child_frame_id: MavFrame::MAV_FRAME_BODY_FRD,
                reset_counter: 0,
                estimator_type: MavEstimatorType::MAV_ESTIMATOR_TYPE_MOCAP,
                quality: 100,
            }))],
            Stream::Imu => {
                let f = [
                    st.specific_force.x,
                    st.specific_force.y,
                    st.specific_force.z,
                ];
                match self.settings.personality {
                    Personality::Px4 => m::highres_imu(time_usec(t), f),
                    Personality::Ardupilot => m::scaled_imu(ms, f),
                }
                .ok()
                .map(|msg| self.out(msg))
                .into_iter()
                .collect()
            }
            Stream::Mocap => {
                let body = |comp: u8, r: &Vector3<f64>, q: [f64; 4]| {
                    m::att_pos_mocap(time_usec(t), q, [r.x, r.y, r.z])
                        .ok()
                        .map(|msg| Outgoing {
                            channel: Channel::Mocap,
                            system_id: self.settings.mocap_system_id,
                            component_id: comp,
                            msg,
                        })
                };
                let qv = quaternion(st.euler.x, st.euler.y, st.euler.z).map(|v| v as f64);
                [
                    body(self.settings.mocap_vehicle_component, &st.r, qv),
                    body(
                        self.settings.mocap_load_component,
                        &st.r_load,
                        [1.0, 0.0, 0.0, 0.0],
                    ),
                ]
                .into_iter()
                .flatten()
                .collect()
            }
        }
    }

    /// The HEARTBEAT this autopilot sends now (encoded by `link::messages`).
    pub fn heartbeat(&self) -> MavMessage {
        m::autopilot_heartbeat(&m::AutopilotStatus {
            autopilot: match self.settings.personality {
                Personality::Px4 => m::AutopilotKind::Px4,
                Personality::Ardupilot => m::AutopilotKind::ArduPilot,
            },
            vehicle_type: MavType::MAV_TYPE_QUADROTOR,
            armed: self.armed,
            custom_mode: self.custom_mode(),
            system_status: if self.armed {
                MavState::MAV_STATE_ACTIVE
            } else if self.in_preflight() {
                MavState::MAV_STATE_UNINIT
            } else {
                MavState::MAV_STATE_STANDBY
            },
        })
    }
}
