//! The simulated autopilot: a pure state machine (time in, messages in, messages and a plant
//! command out) that answers like PX4 (default) or ArduPilot Copter as far as offboard
//! control needs. It owns arming, flight modes and their MAVLink encodings, COMMAND_ACKs,
//! the parameter protocol for the few parameters offboard control reads, the
//! setpoint-stream rule before OFFBOARD, the offboard-loss reactions (PX4: hold, then land;
//! ArduPilot: `GUID_TIMEOUT` levels and holds altitude in GUIDED_NOGPS), an internal
//! hold/land controller, and the telemetry and mocap streams.
//!
//! - [`modes`]: personalities, flight modes and their encodings.
//! - [`settings`]: `[sitl.autopilot]`, with the stream rates.
//! - [`params`]: the parameter protocol.
//! - [`telemetry`]: stream rates, SET_MESSAGE_INTERVAL / REQUEST_DATA_STREAM, samples.
//! - [`control`]: each mode's plant command and the internal hold/land controller.
//!
//! Frames: positions and velocities NED [m, m/s]; body rates FRD [rad/s]; thrust leaves
//! as the plant's collective thrust [N]. Every telemetry sample is stamped with the plant
//! time `t` at which the state handed to [`Autopilot::tick`] was true.

pub mod control;
pub mod modes;
mod params;
pub mod settings;
pub mod telemetry;

pub use control::{angle_boost, battery_compensation, GuidedTarget};
pub use modes::{ardupilot, px4, FlightMode, Personality};
pub use params::{WPNAV_SPEED_DN, WPNAV_SPEED_UP};
pub use settings::{AutopilotSettings, ResolvedRates, StreamRates};
pub use telemetry::{data_stream, quaternion, time_boot_ms, time_usec};

use super::plant::PlantState;
use crate::link::messages as m;
use crate::model::Input;
use mavlink::dialects::ardupilotmega::{
    AttitudeTargetTypemask, MavCmd, MavMessage, MavModeFlag, MavProtocolCapability, MavResult,
    AUTOPILOT_VERSION_DATA, COMMAND_LONG_DATA, SET_ATTITUDE_TARGET_DATA,
    SET_POSITION_TARGET_LOCAL_NED_DATA, TIMESYNC_DATA,
};
use mavlink::MavHeader;
use nalgebra::Vector3;
use params::ParamValues;
use telemetry::{Stream, STREAMS};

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
    /// The stream rates without a request (the personality's, overridden by the config).
    default_rates: ResolvedRates,
    /// The live parameter values.
    params: ParamValues,
    armed: bool,
    mode: FlightMode,
    /// Current stream intervals [s] (None = off).
    intervals: [Option<f64>; 6],
    next_due: [f64; 6],
    /// Time of the latest valid setpoint (ArduPilot: received in GUIDED_NOGPS), and start
    /// of the current continuous stream (PX4's rule before OFFBOARD).
    last_setpoint: Option<(f64, RateSetpoint)>,
    stream_start: Option<f64>,
    /// Hold target NED [m] and heading [rad].
    hold_target: Vector3<f64>,
    hold_yaw: f64,
    /// ArduPilot GUIDED_NOGPS without a fresh setpoint: the altitude held (NED z [m]).
    level_hold_z: Option<f64>,
    /// ArduPilot GUIDED: the latest position or velocity target.
    guided_target: Option<GuidedTarget>,
    /// ArduPilot: the vertical rate target as ramped so far (NED, down positive) [m/s].
    vz_shaped: Option<f64>,
    /// When PX4's offboard-loss failsafe started (None = not in failsafe).
    failsafe_since: Option<f64>,
    /// Since when the vehicle has stood on the ground with the motors idle [s].
    landed_since: Option<f64>,
    /// Thrust of the previous plant command [N].
    last_thrust: f64,
    counters: Counters,
    t: f64,
    /// Integral of the vertical loop of the hold/land controller [m/s²], and the time of
    /// the previous tick [s].
    z_int: f64,
    last_tick: Option<f64>,
    /// When offboard/guided was entered [s]: the loss timer runs from the later of this
    /// and the last setpoint.
    offboard_since: f64,
}

impl Autopilot {
    /// A disarmed autopilot at plant time 0, in POSCTL (PX4) or STABILIZE (ArduPilot).
    pub fn new(settings: AutopilotSettings) -> Self {
        let mode = match settings.personality {
            Personality::Px4 => FlightMode::Position,
            Personality::Ardupilot => FlightMode::Stabilized,
        };
        let mut ap = Autopilot {
            default_rates: settings.stream_rates(),
            params: ParamValues::from_settings(&settings),
            settings,
            armed: false,
            mode,
            intervals: [None; 6],
            next_due: [0.0; 6],
            last_setpoint: None,
            stream_start: None,
            hold_target: Vector3::zeros(),
            hold_yaw: 0.0,
            level_hold_z: None,
            guided_target: None,
            vz_shaped: None,
            failsafe_since: None,
            landed_since: None,
            last_thrust: 0.0,
            counters: Counters::default(),
            t: 0.0,
            z_int: 0.0,
            last_tick: None,
            offboard_since: 0.0,
        };
        for s in STREAMS {
            ap.set_interval(s, s.default_hz(&ap.default_rates));
        }
        ap
    }

    /// Start in flight (the SITL's `start_airborne`: a vehicle already flying, as after a
    /// restart in the air): armed, holding position at the current position, in PX4's
    /// POSCTL or ArduPilot's BRAKE (ArduPilot's LOITER would descend without RC). Not
    /// reachable over MAVLink; arming over the link still needs an explicit command.
    pub fn start_airborne(&mut self, state: &PlantState) {
        self.armed = true;
        let mode = match self.settings.personality {
            Personality::Px4 => FlightMode::Position,
            Personality::Ardupilot => FlightMode::Hold,
        };
        self.set_mode(mode, state);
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
    /// Whether the offboard-loss reaction is active: PX4's failsafe (hold, then land), or
    /// ArduPilot's GUIDED_NOGPS past `GUID_TIMEOUT` without a setpoint (level, altitude
    /// held, still GUIDED_NOGPS).
    pub fn in_failsafe(&self) -> bool {
        self.failsafe_since.is_some() || self.guided_timed_out()
    }
    /// ArduPilot: in GUIDED_NOGPS with no setpoint for longer than `GUID_TIMEOUT` (since
    /// the last one, or since entering the mode).
    pub fn guided_timed_out(&self) -> bool {
        self.settings.personality == Personality::Ardupilot
            && self.mode == FlightMode::Offboard
            && self.t - self.last_update() > self.params.guid_timeout
    }
    /// Counters of refused input.
    pub fn counters(&self) -> Counters {
        self.counters
    }
    /// The HEARTBEAT custom_mode now.
    pub fn custom_mode(&self) -> u32 {
        self.mode.custom_mode(self.settings.personality)
    }
    /// ArduPilot GUIDED's current target, if any.
    pub fn guided_target(&self) -> Option<GuidedTarget> {
        self.guided_target
    }

    /// The later of entering offboard/guided and the last setpoint [s].
    fn last_update(&self) -> f64 {
        self.last_setpoint
            .map_or(self.offboard_since, |(l, _)| l.max(self.offboard_since))
    }

    /// ArduPilot: the setpoint received in GUIDED_NOGPS within `GUID_TIMEOUT`.
    fn fresh_setpoint(&self) -> Option<RateSetpoint> {
        match self.last_setpoint {
            Some((last, sp))
                if last >= self.offboard_since && self.t - last <= self.params.guid_timeout =>
            {
                Some(sp)
            }
            _ => None,
        }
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
            FlightMode::Hold
                | FlightMode::Position
                | FlightMode::AltHold
                | FlightMode::Stabilized
                | FlightMode::Guided
        ) || (mode == FlightMode::Land && self.mode != FlightMode::Land)
        {
            self.hold_target = state.r;
            self.hold_yaw = state.euler.z;
        }
        if mode != self.mode {
            self.landed_since = None;
            self.z_int = 0.0;
            self.level_hold_z = None;
            self.guided_target = None;
            self.vz_shaped = None;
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
    #[allow(deprecated)] // REQUEST_DATA_STREAM: superseded, but ArduPilot still obeys it.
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
                | MavMessage::SET_POSITION_TARGET_LOCAL_NED(_)
                | MavMessage::PARAM_SET(_)
                | MavMessage::PARAM_REQUEST_READ(_)
                | MavMessage::PARAM_REQUEST_LIST(_)
                | MavMessage::REQUEST_DATA_STREAM(_)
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
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(sp) => self.position_target(t, from, sp),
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
                out.extend(self.param_read(r.param_index, &r.param_id[..]));
            }
            MavMessage::PARAM_REQUEST_LIST(r) => {
                if !self.addressed(r.target_system, r.target_component, false) {
                    self.counters.rejected_target += 1;
                    return out;
                }
                out.extend(self.param_list());
            }
            MavMessage::PARAM_SET(s) => {
                if !self.addressed(s.target_system, s.target_component, false) {
                    self.counters.rejected_target += 1;
                    return out;
                }
                out.extend(self.param_set(&s.param_id[..], s.param_value));
            }
            MavMessage::REQUEST_DATA_STREAM(r) => {
                if !self.addressed(r.target_system, r.target_component, true) {
                    self.counters.rejected_target += 1;
                    return out;
                }
                self.request_data_stream(r.req_stream_id as u8, r.req_message_rate, r.start_stop);
            }
            _ => {}
        }
        out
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
                if self.set_message_interval(c.param1, c.param2) {
                    MAV_RESULT_ACCEPTED
                } else {
                    MAV_RESULT_DENIED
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
        let in_mode = self.mode == FlightMode::Offboard;
        if in_mode {
            self.counters.setpoints_obeyed += 1;
        } else {
            self.counters.setpoints_outside_offboard += 1;
            // ArduPilot drops SET_ATTITUDE_TARGET outside the guided modes.
            if self.settings.personality == Personality::Ardupilot {
                return;
            }
        }
        let continuous = matches!(self.last_setpoint, Some((last, _))
            if t - last <= 1.0 / self.settings.offboard_min_rate_hz);
        if !continuous {
            self.stream_start = Some(t);
        }
        self.last_setpoint = Some((t, rsp));
    }

    /// ArduPilot GUIDED: SET_POSITION_TARGET_LOCAL_NED with a position or a velocity
    /// (decoded and validated by `link::messages`). PX4 ignores it here.
    fn position_target(
        &mut self,
        t: f64,
        from: &MavHeader,
        d: &SET_POSITION_TARGET_LOCAL_NED_DATA,
    ) {
        if self.settings.personality != Personality::Ardupilot {
            return;
        }
        if !self.addressed(d.target_system, d.target_component, false) {
            self.counters.rejected_target += 1;
            return;
        }
        let Ok(info) = m::decode_set_position_target(from, d) else {
            self.counters.rejected_setpoint += 1;
            return;
        };
        if self.mode != FlightMode::Guided {
            self.counters.setpoints_outside_offboard += 1;
            return;
        }
        self.counters.setpoints_obeyed += 1;
        if let Some(yaw) = info.yaw {
            self.hold_yaw = yaw;
        }
        self.guided_target = Some(match info.target {
            m::LocalTarget::Position(p) => GuidedTarget::Position {
                position: Vector3::from(p),
                yaw: info.yaw,
            },
            m::LocalTarget::Velocity(v) => GuidedTarget::Velocity {
                velocity: Vector3::from(v),
                yaw: info.yaw,
                since: t,
            },
        });
    }

    /// Advance to plant time `t` [s] with the plant `state` true at `t`: run the failsafes,
    /// compute the plant command (body rates FRD [rad/s], thrust [N]) and emit the
    /// telemetry due, stamped with `t`.
    pub fn tick(&mut self, t: f64, state: &PlantState) -> (Input, Vec<Outgoing>) {
        self.t = t;
        // PX4's offboard-loss failsafe: hold, then land. (ArduPilot's GUID_TIMEOUT is no
        // mode change: GUIDED_NOGPS levels and holds altitude, in `control`.)
        if self.settings.personality == Personality::Px4 {
            if self.mode == FlightMode::Offboard
                && t - self.last_update() > self.params.com_of_loss_t
            {
                self.set_mode(FlightMode::Hold, state);
                self.failsafe_since = Some(t);
            }
            if let (Some(since), FlightMode::Hold) = (self.failsafe_since, self.mode) {
                if t - since >= self.settings.failsafe_hold_time {
                    self.set_mode(FlightMode::Land, state);
                }
            }
        }
        self.auto_disarm(t, state);
        let dt = self
            .last_tick
            .map_or(0.0, |last| (t - last).clamp(0.0, 0.1));
        self.last_tick = Some(t);
        let cmd = self.control(state, dt);
        self.last_thrust = cmd[3];
        (cmd, self.telemetry(t, state))
    }

    /// Auto-disarm on the ground: LAND once the landing is detected (`disarm_after_land`);
    /// ArduPilot in any other mode with the motors idle (throttle at minimum, no RC),
    /// `DISARM_DELAY` after that (ArduCopter's auto_disarm_check).
    fn auto_disarm(&mut self, t: f64, state: &PlantState) {
        if !self.armed {
            return;
        }
        let delay = if self.mode == FlightMode::Land {
            Some(self.settings.disarm_after_land)
        } else if self.settings.personality == Personality::Ardupilot
            && self.params.disarm_delay > 0.0
            && self.last_thrust <= 0.0
        {
            Some(self.settings.disarm_after_land + self.params.disarm_delay)
        } else {
            None
        };
        match delay {
            Some(d) if Self::landed(state) => {
                let since = *self.landed_since.get_or_insert(t);
                if t - since >= d {
                    self.armed = false;
                }
            }
            _ => self.landed_since = None,
        }
    }
}
