//! The simulated autopilot: a pure state machine (time in, messages in, messages and a plant
//! command out) that answers like PX4 (default) or ArduPilot as far as offboard control
//! needs. It owns arming, flight modes and their MAVLink encodings, COMMAND_ACKs, the
//! parameter protocol for the few parameters offboard control reads, the setpoint-stream
//! rule before OFFBOARD, the offboard-loss failsafe (hold, then land), an internal
//! position-hold and land controller, and the telemetry and mocap streams.
//!
//! Frames: positions and velocities NED [m, m/s]; body rates FRD [rad/s]; thrust leaves
//! as the plant's collective thrust [N]. Every telemetry sample is stamped with the plant
//! time `t` at which the state handed to [`Autopilot::tick`] was true.

use super::plant::PlantState;
use crate::link::messages as m;
use crate::link::thrust::ThrustModel;
use crate::model::Input;
use crate::validate::{self, ConfigError};
use mavlink::dialects::ardupilotmega::{
    AttitudeTargetTypemask, MavCmd, MavEstimatorType, MavFrame, MavMessage, MavModeFlag,
    MavParamType, MavProtocolCapability, MavResult, MavState, MavType, AUTOPILOT_VERSION_DATA,
    COMMAND_LONG_DATA, ODOMETRY_DATA, SET_ATTITUDE_TARGET_DATA, TIMESYNC_DATA,
};
use mavlink::MavHeader;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// Which autopilot the SITL imitates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Personality {
    /// PX4: MAV_AUTOPILOT_PX4 (12), OFFBOARD mode, `COM_OF_LOSS_T`.
    #[default]
    Px4,
    /// ArduPilot Copter: MAV_AUTOPILOT_ARDUPILOTMEGA (3), GUIDED_NOGPS, `GUID_OPTIONS`.
    Ardupilot,
}

/// Flight modes, independent of their encoding.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FlightMode {
    /// PX4 STABILIZED (main 7) / ArduPilot STABILIZE (0). No sticks here: holds position.
    Stabilized,
    /// PX4 ALTCTL (main 2) / ArduPilot ALT_HOLD (2). No sticks here: holds position.
    AltHold,
    /// PX4 POSCTL (main 3) / ArduPilot LOITER (5): holds position.
    Position,
    /// PX4 AUTO.LOITER (main 4, sub 3) / ArduPilot BRAKE (17): holds position.
    Hold,
    /// PX4 OFFBOARD (main 6) / ArduPilot GUIDED_NOGPS (20): obeys SET_ATTITUDE_TARGET.
    Offboard,
    /// PX4 AUTO.LAND (main 4, sub 6) / ArduPilot LAND (9): descends and disarms.
    Land,
}

/// PX4 main modes (custom_mode bits 16–23).
pub mod px4 {
    pub const MAIN_MANUAL: u8 = 1;
    pub const MAIN_ALTCTL: u8 = 2;
    pub const MAIN_POSCTL: u8 = 3;
    pub const MAIN_AUTO: u8 = 4;
    pub const MAIN_OFFBOARD: u8 = 6;
    pub const MAIN_STABILIZED: u8 = 7;
    /// AUTO sub modes (custom_mode bits 24–31).
    pub const SUB_AUTO_LOITER: u8 = 3;
    pub const SUB_AUTO_LAND: u8 = 6;
    /// custom_mode for a main and sub mode.
    pub fn custom_mode(main: u8, sub: u8) -> u32 {
        ((main as u32) << 16) | ((sub as u32) << 24)
    }
}

/// ArduPilot Copter mode numbers (custom_mode).
pub mod ardupilot {
    pub const STABILIZE: u32 = 0;
    pub const ALT_HOLD: u32 = 2;
    pub const LOITER: u32 = 5;
    pub const LAND: u32 = 9;
    pub const BRAKE: u32 = 17;
    pub const GUIDED_NOGPS: u32 = 20;
    /// `GUID_OPTIONS` bit 3: SET_ATTITUDE_TARGET thrust is thrust, not a climb rate.
    pub const GUID_OPTIONS_THRUST_AS_THRUST: u32 = 1 << 3;
}

impl FlightMode {
    /// HEARTBEAT custom_mode for `personality`.
    pub fn custom_mode(self, personality: Personality) -> u32 {
        use FlightMode::*;
        match personality {
            Personality::Px4 => match self {
                Stabilized => px4::custom_mode(px4::MAIN_STABILIZED, 0),
                AltHold => px4::custom_mode(px4::MAIN_ALTCTL, 0),
                Position => px4::custom_mode(px4::MAIN_POSCTL, 0),
                Hold => px4::custom_mode(px4::MAIN_AUTO, px4::SUB_AUTO_LOITER),
                Offboard => px4::custom_mode(px4::MAIN_OFFBOARD, 0),
                Land => px4::custom_mode(px4::MAIN_AUTO, px4::SUB_AUTO_LAND),
            },
            Personality::Ardupilot => match self {
                Stabilized => ardupilot::STABILIZE,
                AltHold => ardupilot::ALT_HOLD,
                Position => ardupilot::LOITER,
                Hold => ardupilot::BRAKE,
                Offboard => ardupilot::GUIDED_NOGPS,
                Land => ardupilot::LAND,
            },
        }
    }

    /// Decode DO_SET_MODE's param2 (custom main mode / ArduPilot mode) and param3 (PX4
    /// sub mode). `None` for a mode this SITL does not fly.
    pub fn from_set_mode(personality: Personality, param2: f32, param3: f32) -> Option<Self> {
        if !param2.is_finite() || !param3.is_finite() {
            return None;
        }
        use FlightMode::*;
        match personality {
            Personality::Px4 => match (param2 as u8, param3 as u8) {
                (px4::MAIN_MANUAL, _) | (px4::MAIN_STABILIZED, _) => Some(Stabilized),
                (px4::MAIN_ALTCTL, _) => Some(AltHold),
                (px4::MAIN_POSCTL, _) => Some(Position),
                (px4::MAIN_AUTO, px4::SUB_AUTO_LOITER) => Some(Hold),
                (px4::MAIN_AUTO, px4::SUB_AUTO_LAND) => Some(Land),
                (px4::MAIN_OFFBOARD, _) => Some(Offboard),
                _ => None,
            },
            Personality::Ardupilot => match param2 as u32 {
                ardupilot::STABILIZE => Some(Stabilized),
                ardupilot::ALT_HOLD => Some(AltHold),
                ardupilot::LOITER => Some(Position),
                ardupilot::BRAKE => Some(Hold),
                ardupilot::GUIDED_NOGPS => Some(Offboard),
                ardupilot::LAND => Some(Land),
                _ => None,
            },
        }
    }
}

/// Telemetry stream rates [Hz]; 0 turns a stream off. SET_MESSAGE_INTERVAL changes them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StreamRates {
    /// HEARTBEAT [Hz].
    pub heartbeat_hz: f64,
    /// SYS_STATUS [Hz].
    pub sys_status_hz: f64,
    /// ATTITUDE [Hz].
    pub attitude_hz: f64,
    /// LOCAL_POSITION_NED [Hz].
    pub local_position_hz: f64,
    /// ODOMETRY [Hz].
    pub odometry_hz: f64,
    /// ATT_POS_MOCAP of vehicle and load, each [Hz].
    pub mocap_hz: f64,
}

impl Default for StreamRates {
    fn default() -> Self {
        StreamRates {
            heartbeat_hz: 1.0,
            sys_status_hz: 1.0,
            attitude_hz: 50.0,
            local_position_hz: 30.0,
            odometry_hz: 30.0,
            mocap_hz: 200.0,
        }
    }
}

/// Settings of the simulated autopilot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AutopilotSettings {
    /// Which autopilot to imitate: "px4" or "ardupilot".
    pub personality: Personality,
    /// Our MAVLink system id [-].
    pub system_id: u8,
    /// Our MAVLink component id [-] (1 = MAV_COMP_ID_AUTOPILOT1).
    pub component_id: u8,
    /// GCS system ids whose commands and setpoints are obeyed; empty = any.
    pub gcs_sysids: Vec<u8>,
    /// Thrust model mapping SET_ATTITUDE_TARGET's normalised thrust to newtons (the same
    /// `link::thrust` model `slung fly` uses; linear, f_max = 14 N by default).
    pub thrust: ThrustModel,
    /// Largest body rate obeyed from a setpoint, FRD [rad/s] (PX4 MC_*RATE_MAX ≈ 220°/s).
    pub rate_max: f64,
    /// PX4 `COM_OF_LOSS_T` / ArduPilot `GUID_TIMEOUT`: setpoint gap that triggers the
    /// offboard-loss failsafe [s].
    pub offboard_loss_timeout: f64,
    /// Time spent in hold after an offboard loss before landing [s].
    pub failsafe_hold_time: f64,
    /// PX4: how long setpoints must have streamed before OFFBOARD is accepted [s].
    pub offboard_min_stream: f64,
    /// PX4: lowest setpoint rate that counts as a stream [Hz].
    pub offboard_min_rate_hz: f64,
    /// ArduPilot `GUID_OPTIONS` bitmask (ArduPilot's default 0; bit 3 = thrust as thrust).
    pub guid_options: u32,
    /// Total mass the internal hold/land controller assumes, vehicle plus load [kg].
    pub hold_mass: f64,
    /// Descent speed of the land mode [m/s].
    pub land_speed: f64,
    /// Time on the ground in land mode before auto-disarm [s].
    pub disarm_after_land: f64,
    /// Telemetry rates.
    pub rates: StreamRates,
    /// System id of the mocap system [-].
    pub mocap_system_id: u8,
    /// Component id of the vehicle's mocap body [-].
    pub mocap_vehicle_component: u8,
    /// Component id of the load's mocap body [-].
    pub mocap_load_component: u8,
}

impl Default for AutopilotSettings {
    fn default() -> Self {
        AutopilotSettings {
            personality: Personality::Px4,
            system_id: 1,
            component_id: 1,
            gcs_sysids: Vec::new(),
            thrust: ThrustModel::default(),
            rate_max: 220f64.to_radians(),
            offboard_loss_timeout: 1.0,
            failsafe_hold_time: 3.0,
            offboard_min_stream: 1.0,
            offboard_min_rate_hz: 2.0,
            guid_options: 0,
            hold_mass: 1.13,
            land_speed: 0.5,
            disarm_after_land: 1.0,
            rates: StreamRates::default(),
            mocap_system_id: 200,
            mocap_vehicle_component: 1,
            mocap_load_component: 2,
        }
    }
}

impl AutopilotSettings {
    /// Check every field; `prefix` is the TOML section name used in messages.
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        let f = |n: &str| format!("{prefix}.{n}");
        if self.system_id == 0 {
            return Err(ConfigError::new(f("system_id"), 0, "must be 1..=255"));
        }
        if self.gcs_sysids.contains(&0) {
            return Err(ConfigError::new(
                f("gcs_sysids"),
                format!("{:?}", self.gcs_sysids),
                "system ids must be 1..=255 (0 is the broadcast id, never a sender)",
            ));
        }
        self.thrust.validate(&f("thrust"))?;
        validate::positive(&f("rate_max"), self.rate_max)?;
        validate::within(
            &f("offboard_loss_timeout"),
            self.offboard_loss_timeout,
            0.05,
            60.0,
        )?;
        validate::within(
            &f("failsafe_hold_time"),
            self.failsafe_hold_time,
            0.0,
            600.0,
        )?;
        validate::within(
            &f("offboard_min_stream"),
            self.offboard_min_stream,
            0.0,
            60.0,
        )?;
        validate::within(
            &f("offboard_min_rate_hz"),
            self.offboard_min_rate_hz,
            0.1,
            1000.0,
        )?;
        validate::positive(&f("hold_mass"), self.hold_mass)?;
        validate::within(&f("land_speed"), self.land_speed, 0.05, 5.0)?;
        validate::within(&f("disarm_after_land"), self.disarm_after_land, 0.0, 60.0)?;
        let r = &self.rates;
        for (n, v) in [
            ("heartbeat_hz", r.heartbeat_hz),
            ("sys_status_hz", r.sys_status_hz),
            ("attitude_hz", r.attitude_hz),
            ("local_position_hz", r.local_position_hz),
            ("odometry_hz", r.odometry_hz),
            ("mocap_hz", r.mocap_hz),
        ] {
            validate::within(&format!("{}.{n}", f("rates")), v, 0.0, 1000.0)?;
        }
        if self.mocap_vehicle_component == self.mocap_load_component {
            return Err(ConfigError::new(
                f("mocap_load_component"),
                self.mocap_load_component,
                "must differ from mocap_vehicle_component",
            ));
        }
        Ok(())
    }

    /// Thrust [N] for a normalised thrust `norm` ∈ [0, 1].
    pub fn thrust_newtons(&self, norm: f64) -> f64 {
        self.thrust.thrust_n(norm)
    }
}

/// Where an outgoing message goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Channel {
    /// The vehicle link (autopilot messages).
    Vehicle,
    /// The mocap stream (on the vehicle link or a separate one).
    Mocap,
}

/// One message to send, with the header ids it is sent under (sequence set by the sender).
#[derive(Debug, Clone, PartialEq)]
pub struct Outgoing {
    pub channel: Channel,
    pub system_id: u8,
    pub component_id: u8,
    pub msg: MavMessage,
}

/// Counters of what was refused, for the allow-list and hardening reports.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counters {
    /// Messages from a system id not in `gcs_sysids`.
    pub rejected_sender: u64,
    /// Commands/setpoints/params addressed to another system or component.
    pub rejected_target: u64,
    /// Setpoints with an unsupported type_mask or non-finite fields.
    pub rejected_setpoint: u64,
    /// Valid setpoints received outside offboard/guided mode (counted, not obeyed).
    pub setpoints_outside_offboard: u64,
    /// Setpoints obeyed.
    pub setpoints_obeyed: u64,
}

/// Stream ids for scheduling.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Stream {
    Heartbeat,
    SysStatus,
    Attitude,
    LocalPosition,
    Odometry,
    Mocap,
}

const STREAMS: [Stream; 6] = [
    Stream::Heartbeat,
    Stream::SysStatus,
    Stream::Attitude,
    Stream::LocalPosition,
    Stream::Odometry,
    Stream::Mocap,
];

impl Stream {
    fn from_msg_id(id: u32) -> Option<Self> {
        Some(match id {
            0 => Stream::Heartbeat,
            1 => Stream::SysStatus,
            30 => Stream::Attitude,
            32 => Stream::LocalPosition,
            331 => Stream::Odometry,
            138 => Stream::Mocap,
            _ => return None,
        })
    }
    fn default_hz(self, r: &StreamRates) -> f64 {
        match self {
            Stream::Heartbeat => r.heartbeat_hz,
            Stream::SysStatus => r.sys_status_hz,
            Stream::Attitude => r.attitude_hz,
            Stream::LocalPosition => r.local_position_hz,
            Stream::Odometry => r.odometry_hz,
            Stream::Mocap => r.mocap_hz,
        }
    }
    fn index(self) -> usize {
        STREAMS.iter().position(|s| *s == self).unwrap_or(0)
    }
}

/// An obeyed offboard setpoint: FRD body rates [rad/s] and normalised thrust [0, 1].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RateSetpoint {
    pub rates: Vector3<f64>,
    pub thrust_norm: f64,
}

/// The simulated autopilot.
#[derive(Debug, Clone)]
pub struct Autopilot {
    settings: AutopilotSettings,
    armed: bool,
    mode: FlightMode,
    /// Current stream intervals [s] (None = off).
    intervals: [Option<f64>; 6],
    next_due: [f64; 6],
    /// Time of the latest valid setpoint, and start of the current continuous stream.
    last_setpoint: Option<(f64, RateSetpoint)>,
    stream_start: Option<f64>,
    /// Hold target NED [m] and heading [rad].
    hold_target: Vector3<f64>,
    hold_yaw: f64,
    /// When the offboard-loss failsafe started (None = not in failsafe).
    failsafe_since: Option<f64>,
    landed_since: Option<f64>,
    counters: Counters,
    offboard_loss_timeout: f64,
    guid_options: u32,
    t: f64,
    /// Integral of the vertical loop of the hold/land controller [m/s²], and the time of
    /// the previous tick [s].
    z_int: f64,
    last_tick: Option<f64>,
    /// When offboard/guided was entered [s]: the loss timer runs from the later of this
    /// and the last setpoint.
    offboard_since: f64,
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

fn param_name(id: &[u8]) -> String {
    let end = id.iter().position(|b| *b == 0).unwrap_or(id.len());
    String::from_utf8_lossy(&id[..end]).into_owned()
}

fn wrap_pi(a: f64) -> f64 {
    let mut a = a % std::f64::consts::TAU;
    if a > std::f64::consts::PI {
        a -= std::f64::consts::TAU;
    } else if a < -std::f64::consts::PI {
        a += std::f64::consts::TAU;
    }
    a
}

impl Autopilot {
    /// A disarmed autopilot at plant time 0, in POSCTL (PX4) or STABILIZE (ArduPilot).
    pub fn new(settings: AutopilotSettings) -> Self {
        let mode = match settings.personality {
            Personality::Px4 => FlightMode::Position,
            Personality::Ardupilot => FlightMode::Stabilized,
        };
        let mut ap = Autopilot {
            offboard_loss_timeout: settings.offboard_loss_timeout,
            guid_options: settings.guid_options,
            settings,
            armed: false,
            mode,
            intervals: [None; 6],
            next_due: [0.0; 6],
            last_setpoint: None,
            stream_start: None,
            hold_target: Vector3::zeros(),
            hold_yaw: 0.0,
            failsafe_since: None,
            landed_since: None,
            counters: Counters::default(),
            t: 0.0,
            z_int: 0.0,
            last_tick: None,
            offboard_since: 0.0,
        };
        for s in STREAMS {
            ap.set_interval(s, s.default_hz(&ap.settings.rates));
        }
        ap
    }

    /// Start in flight (the SITL's `start_airborne`: a vehicle already flying, as after a
    /// restart in the air): armed, holding position at the current position. Not reachable
    /// over MAVLink; arming over the link still needs an explicit command.
    pub fn start_airborne(&mut self, state: &PlantState) {
        self.armed = true;
        self.set_mode(FlightMode::Position, state);
    }

    /// The settings.
    pub fn settings(&self) -> &AutopilotSettings {
        &self.settings
    }
    /// Whether the motors are armed.
    pub fn armed(&self) -> bool {
        self.armed
    }
    /// Current flight mode.
    pub fn mode(&self) -> FlightMode {
        self.mode
    }
    /// Whether the offboard-loss failsafe is active.
    pub fn in_failsafe(&self) -> bool {
        self.failsafe_since.is_some()
    }
    /// Counters of refused input.
    pub fn counters(&self) -> Counters {
        self.counters
    }
    /// The HEARTBEAT custom_mode now.
    pub fn custom_mode(&self) -> u32 {
        self.mode.custom_mode(self.settings.personality)
    }
    /// The current interval of the stream of MAVLink message `msg_id` [s], if on.
    pub fn stream_interval(&self, msg_id: u32) -> Option<f64> {
        Stream::from_msg_id(msg_id).and_then(|s| self.intervals[s.index()])
    }

    fn set_interval(&mut self, s: Stream, hz: f64) {
        let i = s.index();
        self.intervals[i] = (hz > 0.0 && hz.is_finite()).then(|| 1.0 / hz);
        self.next_due[i] = self.t;
    }

    fn out(&self, msg: MavMessage) -> Outgoing {
        Outgoing {
            channel: Channel::Vehicle,
            system_id: self.settings.system_id,
            component_id: self.settings.component_id,
            msg,
        }
    }

    fn sender_allowed(&self, from: &MavHeader) -> bool {
        self.settings.gcs_sysids.is_empty()
            || self
                .settings
                .gcs_sysids
                .iter()
                .any(|s| *s as u32 == from.system_id)
    }

    fn addressed(&self, sys: u8, comp: u8, allow_broadcast_sys: bool) -> bool {
        (sys == self.settings.system_id || (allow_broadcast_sys && sys == 0))
            && (comp == self.settings.component_id || comp == 0)
    }

    fn set_mode(&mut self, mode: FlightMode, state: &PlantState) {
        if matches!(
            mode,
            FlightMode::Hold | FlightMode::Position | FlightMode::AltHold | FlightMode::Stabilized
        ) || (mode == FlightMode::Land && self.mode != FlightMode::Land)
        {
            self.hold_target = state.r;
            self.hold_yaw = state.euler.z;
        }
        if mode != self.mode {
            self.landed_since = None;
            self.z_int = 0.0;
        }
        if mode == FlightMode::Offboard {
            self.failsafe_since = None;
            if self.mode != FlightMode::Offboard {
                self.offboard_since = self.t;
                // Hold here until a setpoint arrives (ArduPilot may enter without one).
                self.hold_target = state.r;
                self.hold_yaw = state.euler.z;
            }
        }
        self.mode = mode;
    }

    fn stream_ok(&self, t: f64) -> bool {
        match (self.stream_start, self.last_setpoint) {
            (Some(start), Some((last, _))) => {
                t - last <= 1.0 / self.settings.offboard_min_rate_hz
                    && last - start >= self.settings.offboard_min_stream - 1e-9
            }
            _ => false,
        }
    }

    /// Handle one incoming message from `from` at plant time `t` [s], with the plant
    /// `state` as the autopilot's estimate. Returns the replies.
    pub fn handle(
        &mut self,
        t: f64,
        from: &MavHeader,
        msg: &MavMessage,
        state: &PlantState,
    ) -> Vec<Outgoing> {
        self.t = t;
        let mut out = Vec::new();
        let needs_gcs = matches!(
            msg,
            MavMessage::COMMAND_LONG(_)
                | MavMessage::COMMAND_INT(_)
                | MavMessage::SET_ATTITUDE_TARGET(_)
                | MavMessage::PARAM_SET(_)
                | MavMessage::PARAM_REQUEST_READ(_)
                | MavMessage::PARAM_REQUEST_LIST(_)
        );
        if needs_gcs && !self.sender_allowed(from) {
            self.counters.rejected_sender += 1;
            return out;
        }
        match msg {
            MavMessage::COMMAND_LONG(c) => {
                if !self.addressed(c.target_system, c.target_component, true) {
                    self.counters.rejected_target += 1;
                    return out;
                }
                self.command(t, from, c, state, &mut out);
            }
            MavMessage::COMMAND_INT(c) => {
                if !self.addressed(c.target_system, c.target_component, true) {
                    self.counters.rejected_target += 1;
                    return out;
                }
                // Same command set as COMMAND_LONG; x, y, z carry params 5–7.
                let long = COMMAND_LONG_DATA {
                    param1: c.param1,
                    param2: c.param2,
                    param3: c.param3,
                    param4: c.param4,
                    param5: c.x as f32,
                    param6: c.y as f32,
                    param7: c.z,
                    command: c.command,
                    target_system: c.target_system,
                    target_component: c.target_component,
                    confirmation: 0,
                };
                self.command(t, from, &long, state, &mut out);
            }
            MavMessage::SET_ATTITUDE_TARGET(sp) => self.setpoint(t, sp),
            // Time sync (MAVSDK, MAVROS): answer a request with our clock, the plant time.
            MavMessage::TIMESYNC(ts) if ts.tc1 == 0 => {
                out.push(self.out(MavMessage::TIMESYNC(TIMESYNC_DATA {
                    tc1: (t.max(0.0) * 1e9) as i64,
                    ts1: ts.ts1,
                    target_system: from.system_id.min(255) as u8,
                    target_component: from.component_id,
                })));
            }
            MavMessage::PARAM_REQUEST_READ(r) => {
                if !self.addressed(r.target_system, r.target_component, false) {
                    self.counters.rejected_target += 1;
                    return out;
                }
                let name = param_name(&r.param_id[..]);
                let params = self.param_table();
                let found = if r.param_index >= 0 {
                    params.get(r.param_index as usize).map(|p| p.0)
                } else {
                    params.iter().find(|p| p.0 == name).map(|p| p.0)
                };
                if let Some(n) = found {
                    out.extend(self.param_value(n));
                }
            }
            MavMessage::PARAM_REQUEST_LIST(r) => {
                if !self.addressed(r.target_system, r.target_component, false) {
                    self.counters.rejected_target += 1;
                    return out;
                }
                for (n, _, _) in self.param_table() {
                    out.extend(self.param_value(n));
                }
            }
            MavMessage::PARAM_SET(s) => {
                if !self.addressed(s.target_system, s.target_component, false) {
                    self.counters.rejected_target += 1;
                    return out;
                }
                let name = param_name(&s.param_id[..]);
                if let Some((n, _, _)) = self.param_table().into_iter().find(|p| p.0 == name) {
                    self.set_param(n, s.param_value);
                    out.extend(self.param_value(n));
                }
            }
            _ => {}
        }
        out
    }

    /// The parameters this SITL knows: (name, value, type).
    fn param_table(&self) -> Vec<(&'static str, f32, MavParamType)> {
        match self.settings.personality {
            Personality::Px4 => vec![(
                "COM_OF_LOSS_T",
                self.offboard_loss_timeout as f32,
                MavParamType::MAV_PARAM_TYPE_REAL32,
            )],
            Personality::Ardupilot => vec![
                (
                    "GUID_OPTIONS",
                    self.guid_options as f32,
                    MavParamType::MAV_PARAM_TYPE_INT32,
                ),
                (
                    "GUID_TIMEOUT",
                    self.offboard_loss_timeout as f32,
                    MavParamType::MAV_PARAM_TYPE_REAL32,
                ),
            ],
        }
    }

    fn set_param(&mut self, name: &str, v: f32) {
        if !v.is_finite() {
            return;
        }
        match name {
            "COM_OF_LOSS_T" | "GUID_TIMEOUT" => {
                self.offboard_loss_timeout = (v as f64).clamp(0.05, 60.0);
            }
            // ArduPilot sends integer parameters C-cast into the float.
            "GUID_OPTIONS" if v >= 0.0 => self.guid_options = v as u32,
            _ => {}
        }
    }

    /// The current value of parameter `name` as ArduPilot/PX4 report it.
    pub fn param(&self, name: &str) -> Option<f32> {
        self.param_table()
            .into_iter()
            .find(|p| p.0 == name)
            .map(|p| p.1)
    }

    fn param_value(&self, name: &str) -> Option<Outgoing> {
        let table = self.param_table();
        let count = table.len() as u16;
        let (i, (n, v, ty)) = table.into_iter().enumerate().find(|(_, p)| p.0 == name)?;
        m::param_value(n, v, ty, count, i as u16)
            .ok()
            .map(|msg| self.out(msg))
    }

    fn ack(&self, from: &MavHeader, command: MavCmd, result: MavResult) -> Outgoing {
        self.out(m::command_ack(
            command,
            result,
            m::Target {
                system: from.system_id.min(255) as u8,
                component: from.component_id,
            },
        ))
    }

    fn landed(state: &PlantState) -> bool {
        state.r.z >= -0.02 && state.v_ned().norm() < 0.1
    }

    fn command(
        &mut self,
        t: f64,
        from: &MavHeader,
        c: &COMMAND_LONG_DATA,
        state: &PlantState,
        out: &mut Vec<Outgoing>,
    ) {
        use MavResult::*;
        let result = match c.command {
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => {
                if c.param1 == 1.0 {
                    if !self.armed {
                        self.armed = true;
                        self.landed_since = None;
                        if self.mode != FlightMode::Offboard {
                            self.set_mode(self.mode, state);
                        }
                    }
                    MAV_RESULT_ACCEPTED
                } else if c.param1 == 0.0 {
                    if Self::landed(state) || c.param2 == 21196.0 {
                        self.armed = false;
                        MAV_RESULT_ACCEPTED
                    } else {
                        MAV_RESULT_DENIED
                    }
                } else {
                    MAV_RESULT_DENIED
                }
            }
            MavCmd::MAV_CMD_DO_SET_MODE => {
                let custom = c.param1.is_finite()
                    && (c.param1 as u32)
                        & MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.bits() as u32
                        != 0;
                match FlightMode::from_set_mode(self.settings.personality, c.param2, c.param3) {
                    None => MAV_RESULT_UNSUPPORTED,
                    Some(_) if !custom => MAV_RESULT_DENIED,
                    Some(FlightMode::Offboard)
                        if self.settings.personality == Personality::Px4 && !self.stream_ok(t) =>
                    {
                        MAV_RESULT_TEMPORARILY_REJECTED
                    }
                    Some(m) => {
                        self.failsafe_since = None;
                        self.set_mode(m, state);
                        MAV_RESULT_ACCEPTED
                    }
                }
            }
            MavCmd::MAV_CMD_NAV_LAND => {
                self.failsafe_since = None;
                self.set_mode(FlightMode::Land, state);
                MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => {
                match (c.param1.is_finite(), Stream::from_msg_id(c.param1 as u32)) {
                    (true, Some(s)) if c.param2.is_finite() => {
                        let us = c.param2 as f64;
                        if us < 0.0 {
                            self.set_interval(s, 0.0);
                        } else if us == 0.0 {
                            self.set_interval(s, s.default_hz(&self.settings.rates));
                        } else {
                            self.set_interval(s, (1e6 / us).min(1000.0));
                        }
                        MAV_RESULT_ACCEPTED
                    }
                    _ => MAV_RESULT_DENIED,
                }
            }
            MavCmd::MAV_CMD_REQUEST_MESSAGE => {
                if !c.param1.is_finite() {
                    MAV_RESULT_DENIED
                } else {
                    match c.param1 as u32 {
                        148 => {
                            out.push(self.ack(from, c.command, MAV_RESULT_ACCEPTED));
                            out.push(self.autopilot_version());
                            return;
                        }
                        id => match Stream::from_msg_id(id) {
                            Some(s) => {
                                out.push(self.ack(from, c.command, MAV_RESULT_ACCEPTED));
                                out.extend(self.sample(s, t, state));
                                return;
                            }
                            None => MAV_RESULT_UNSUPPORTED,
                        },
                    }
                }
            }
            #[allow(deprecated)] // MAVSDK still sends it (520).
            MavCmd::MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES => {
                out.push(self.ack(from, c.command, MAV_RESULT_ACCEPTED));
                out.push(self.autopilot_version());
                return;
            }
            _ => MAV_RESULT_UNSUPPORTED,
        };
        out.push(self.ack(from, c.command, result));
    }

    fn autopilot_version(&self) -> Outgoing {
        use MavProtocolCapability as C;
        let (enc, ver) = match self.settings.personality {
            Personality::Px4 => (
                C::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE,
                0x010E_00FF,
            ),
            Personality::Ardupilot => (C::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST, 0x0405_00FF),
        };
        self.out(MavMessage::AUTOPILOT_VERSION(AUTOPILOT_VERSION_DATA {
            capabilities: C::MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | C::MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | C::MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | C::MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | enc,
            uid: 0x5C17_0000_0000_0001,
            flight_sw_version: ver,
            ..AUTOPILOT_VERSION_DATA::DEFAULT
        }))
    }

    fn setpoint(&mut self, t: f64, sp: &SET_ATTITUDE_TARGET_DATA) {
        if !self.addressed(sp.target_system, sp.target_component, false) {
            self.counters.rejected_target += 1;
            return;
        }
        use AttitudeTargetTypemask as M;
        let m = sp.type_mask;
        let rates_used = !m.intersects(
            M::ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
                | M::ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
                | M::ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE,
        );
        let ok_mask = m.contains(M::ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE)
            && rates_used
            && !m.intersects(
                M::ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE
                    | M::ATTITUDE_TARGET_TYPEMASK_THRUST_BODY_SET,
            );
        let vals = [
            sp.body_roll_rate,
            sp.body_pitch_rate,
            sp.body_yaw_rate,
            sp.thrust,
        ];
        if !ok_mask || vals.iter().any(|v| !v.is_finite()) {
            self.counters.rejected_setpoint += 1;
            return;
        }
        let rm = self.settings.rate_max;
        let rsp = RateSetpoint {
            rates: Vector3::new(
                (sp.body_roll_rate as f64).clamp(-rm, rm),
                (sp.body_pitch_rate as f64).clamp(-rm, rm),
                (sp.body_yaw_rate as f64).clamp(-rm, rm),
            ),
            thrust_norm: (sp.thrust as f64).clamp(0.0, 1.0),
        };
        let continuous = matches!(self.last_setpoint, Some((last, _))
            if t - last <= 1.0 / self.settings.offboard_min_rate_hz);
        if !continuous {
            self.stream_start = Some(t);
        }
        self.last_setpoint = Some((t, rsp));
        if self.mode == FlightMode::Offboard {
            self.counters.setpoints_obeyed += 1;
        } else {
            self.counters.setpoints_outside_offboard += 1;
        }
    }

    /// Advance to plant time `t` [s] with the plant `state` true at `t`: run the failsafes,
    /// compute the plant command (body rates FRD [rad/s], thrust [N]) and emit the
    /// telemetry due, stamped with `t`.
    pub fn tick(&mut self, t: f64, state: &PlantState) -> (Input, Vec<Outgoing>) {
        self.t = t;
        // Offboard-loss failsafe: hold, then land.
        if self.mode == FlightMode::Offboard {
            let last = self
                .last_setpoint
                .map_or(self.offboard_since, |(l, _)| l.max(self.offboard_since));
            let lost = t - last > self.offboard_loss_timeout;
            if lost {
                self.set_mode(FlightMode::Hold, state);
                self.failsafe_since = Some(t);
            }
        }
        if let (Some(since), FlightMode::Hold) = (self.failsafe_since, self.mode) {
            if t - since >= self.settings.failsafe_hold_time {
                self.set_mode(FlightMode::Land, state);
            }
        }
        // Auto-disarm after landing in land mode.
        if self.mode == FlightMode::Land && self.armed && Self::landed(state) {
            let since = *self.landed_since.get_or_insert(t);
            if t - since >= self.settings.disarm_after_land {
                self.armed = false;
            }
        }
        let dt = self
            .last_tick
            .map_or(0.0, |last| (t - last).clamp(0.0, 0.1));
        self.last_tick = Some(t);
        let cmd = self.control(state, dt);
        (cmd, self.telemetry(t, state))
    }

    /// The plant command now.
    fn control(&mut self, state: &PlantState, dt: f64) -> Input {
        if !self.armed {
            return Input::zeros();
        }
        match self.mode {
            FlightMode::Offboard => match self.last_setpoint {
                Some((last, sp)) if self.t - last <= self.offboard_loss_timeout => {
                    let thrust_as_thrust = self.settings.personality == Personality::Px4
                        || self.guid_options & ardupilot::GUID_OPTIONS_THRUST_AS_THRUST != 0;
                    let f_t = if thrust_as_thrust {
                        self.settings.thrust_newtons(sp.thrust_norm)
                    } else {
                        // ArduPilot without GUID_OPTIONS bit 3: thrust is a climb rate,
                        // 0.5 = hold height, 0 / 1 = full descent / climb at 2.5 m/s.
                        let climb = (sp.thrust_norm - 0.5) * 2.0 * 2.5;
                        self.vertical_thrust(state, -climb)
                    };
                    Input::new(sp.rates.x, sp.rates.y, sp.rates.z, f_t)
                }
                _ => {
                    if self.hold_target.z > -0.1 && Self::landed(state) {
                        return Input::zeros();
                    }
                    self.position_control(state, self.hold_target, None, dt)
                }
            },
            FlightMode::Land => {
                if Self::landed(state) {
                    return Input::zeros();
                }
                let mut target = self.hold_target;
                target.z = state.r.z;
                self.position_control(state, target, Some(self.settings.land_speed), dt)
            }
            _ => {
                // Holding on the ground: idle.
                if self.hold_target.z > -0.1 && Self::landed(state) {
                    return Input::zeros();
                }
                self.position_control(state, self.hold_target, None, dt)
            }
        }
    }

    /// Thrust [N] that tracks a vertical velocity `vz_ref` (NED, down positive) [m/s].
    fn vertical_thrust(&self, state: &PlantState, vz_ref: f64) -> f64 {
        let g = 9.81;
        let v = state.v_ned();
        let a_z = 3.0 * (vz_ref - v.z);
        let tilt = (state.euler.x.cos() * state.euler.y.cos()).max(0.5);
        (self.settings.hold_mass * (g - a_z) / tilt).clamp(0.0, self.settings.thrust.max_thrust_n())
    }

    /// Cascaded hold controller: position PD → acceleration → tilt → body rates (P), and
    /// thrust from the vertical acceleration. `descend` overrides z with a descent speed.
    fn position_control(
        &mut self,
        state: &PlantState,
        target: Vector3<f64>,
        descend: Option<f64>,
        dt: f64,
    ) -> Input {
        let g = 9.81;
        let v = state.v_ned();
        let e = target - state.r;
        let mut a = Vector3::new(1.2 * e.x - 1.8 * v.x, 1.2 * e.y - 1.8 * v.y, 0.0);
        // Vertical loop with an integrator: the mass hanging on the vehicle changes when
        // the load touches down or lifts off.
        let (a_z, di) = match descend {
            Some(vd) => (3.0 * (vd - v.z), 2.0 * (vd - v.z)),
            None => (2.5 * e.z - 3.0 * v.z, 1.0 * e.z),
        };
        self.z_int = (self.z_int + di * dt).clamp(-5.0, 5.0);
        a.z = a_z + self.z_int;
        let ah = (a.x * a.x + a.y * a.y).sqrt();
        if ah > 3.0 {
            a.x *= 3.0 / ah;
            a.y *= 3.0 / ah;
        }
        a.z = a.z.clamp(-4.0, 4.0);
        let (sp, cp) = state.euler.z.sin_cos();
        // Acceleration in the heading frame → small-angle tilt.
        let a_fwd = cp * a.x + sp * a.y;
        let a_right = -sp * a.x + cp * a.y;
        let lim = 0.35;
        let theta_ref = (-a_fwd / g).clamp(-lim, lim);
        let phi_ref = (a_right / g).clamp(-lim, lim);
        let k_att = 6.0;
        let p = k_att * (phi_ref - state.euler.x);
        let q = k_att * (theta_ref - state.euler.y);
        let r = 2.0 * wrap_pi(self.hold_yaw - state.euler.z);
        let rm = self.settings.rate_max;
        let tilt = (state.euler.x.cos() * state.euler.y.cos()).max(0.5);
        let f_t = (self.settings.hold_mass * (g - a.z) / tilt)
            .clamp(0.0, self.settings.thrust.max_thrust_n());
        Input::new(p.clamp(-rm, rm), q.clamp(-rm, rm), r.clamp(-rm, rm), f_t)
    }

    fn telemetry(&mut self, t: f64, state: &PlantState) -> Vec<Outgoing> {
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
    fn sample(&self, s: Stream, t: f64, st: &PlantState) -> Vec<Outgoing> {
        let ms = time_boot_ms(t);
        let q = quaternion(st.euler.x, st.euler.y, st.euler.z);
        let v = st.v_ned();
        match s {
            Stream::Heartbeat => vec![self.out(self.heartbeat())],
            Stream::SysStatus => m::sys_status(12.4, 8.0, 90)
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
            } else {
                MavState::MAV_STATE_STANDBY
            },
        })
    }
}
