//! The simulated autopilot: a pure state machine (time in, messages in, messages and a plant
//! command out) that answers like PX4 (default) or ArduPilot Copter as far as offboard
//! control needs. It owns arming, flight modes and their MAVLink encodings, COMMAND_ACKs,
//! the parameter protocol for the few parameters offboard control reads, the
//! setpoint-stream rule before OFFBOARD, the offboard-loss reactions (PX4: hold, then land;
//! ArduPilot: `GUID_TIMEOUT` levels and holds altitude in GUIDED_NOGPS), an internal
//! hold/land controller, and the telemetry and mocap streams.
//!
//! - [`modes`]: personalities, flight modes and their encodings.
//! - `input`: commands, setpoints, parameters and stream requests received.
//! - [`settings`]: `[sitl.autopilot]`, with the stream rates.
//! - [`params`]: the parameter protocol.
//! - [`telemetry`]: stream rates, SET_MESSAGE_INTERVAL / REQUEST_DATA_STREAM, samples.
//! - [`control`]: each mode's plant command and the internal hold/land controller.
//! - [`timesync`]: PX4's TIMESYNC requests and what their answers show.
//!
//! Frames: positions and velocities NED [m, m/s]; body rates FRD [rad/s]; thrust leaves
//! as the plant's collective thrust [N]. Every telemetry sample is stamped with the plant
//! time `t` at which the state handed to [`Autopilot::tick`] was true.

pub mod control;
mod input;
pub mod modes;
mod params;
pub mod settings;
pub mod telemetry;
pub mod timesync;

pub use control::{angle_boost, battery_compensation, GuidedTarget};
pub use modes::{ardupilot, px4, FlightMode, Personality};
pub use params::{WPNAV_SPEED_DN, WPNAV_SPEED_UP};
pub use settings::{AutopilotSettings, ResolvedRates, StreamRates};
pub use telemetry::{data_stream, quaternion, time_boot_ms, time_usec};
pub use timesync::TimesyncStats;

use super::plant::PlantState;
use crate::model::Input;
use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::MavHeader;
use nalgebra::Vector3;
use params::ParamValues;
use telemetry::STREAMS;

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
    intervals: [Option<f64>; STREAMS.len()],
    next_due: [f64; STREAMS.len()],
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
    /// ArduPilot GUIDED_NOGPS: the body-rate target as input shaping has slewed it so far
    /// (`ATC_ACCEL_R_MAX`, `ATC_ACCEL_P_MAX`), FRD [rad/s]; None outside rate control.
    rates_shaped: Option<Vector3<f64>>,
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
    /// ARM refusals so far (the STATUSTEXT id of the next one's words).
    refusals: u16,
    /// PX4 in POSCTL after an offboard loss with no RC: descending to the ground.
    no_rc_descent: bool,
    /// The geodetic origin of the local frame, where one is simulated (the payload's):
    /// GPS_GLOBAL_ORIGIN on request.
    origin: Option<crate::model::geo::Geodetic>,
    /// PX4: its TIMESYNC requests and their answers (`None`: not sent, as ArduPilot's
    /// personality and in lockstep).
    timesync: Option<timesync::Requester>,
}

impl Autopilot {
    /// A disarmed autopilot at plant time 0, in POSCTL (PX4) or STABILIZE (ArduPilot).
    pub fn new(settings: AutopilotSettings) -> Self {
        // PX4 asks for the time at 10 Hz from boot; ArduPilot's personality does not.
        let timesync =
            (settings.personality == Personality::Px4).then(timesync::Requester::default);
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
            intervals: [None; STREAMS.len()],
            next_due: [0.0; STREAMS.len()],
            last_setpoint: None,
            stream_start: None,
            hold_target: Vector3::zeros(),
            rates_shaped: None,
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
            refusals: 0,
            no_rc_descent: false,
            origin: None,
            timesync,
        };
        for s in STREAMS {
            ap.set_interval(s, s.default_hz(&ap.default_rates));
        }
        ap
    }

    /// Stop sending PX4's TIMESYNC requests (lockstep: the server's requests are its
    /// markers, and fly would take ours for them).
    pub fn stop_timesync_requests(&mut self) {
        self.timesync = None;
    }

    /// What PX4's TIMESYNC requests have seen answered (`None` when none are sent).
    pub fn timesync(&self) -> Option<TimesyncStats> {
        self.timesync.as_ref().map(|r| r.stats())
    }

    /// The geodetic origin of the local NED frame, sent as GPS_GLOBAL_ORIGIN when asked
    /// (MAV_CMD_REQUEST_MESSAGE 49; refused while there is none).
    pub fn set_origin(&mut self, origin: crate::model::geo::Geodetic) {
        self.origin = Some(origin);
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

    /// True while the simulated preflight checks fail (`preflight_s`).
    pub fn in_preflight(&self) -> bool {
        self.t < self.settings.preflight_s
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
            self.no_rc_descent = false;
            match self.settings.personality {
                Personality::Px4 => self.z_int = 0.0,
                // ArduCopter initialises the new mode's vertical controller from the
                // throttle it is flying with.
                Personality::Ardupilot => self.init_vertical(state),
            }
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

    /// Advance to plant time `t` [s] with the plant `state` true at `t`: run the failsafes,
    /// compute the plant command (body rates FRD [rad/s], thrust [N]) and emit the
    /// telemetry due, stamped with `t`.
    pub fn tick(&mut self, t: f64, state: &PlantState) -> (Input, Vec<Outgoing>) {
        self.t = t;
        // PX4's offboard-loss failsafe, per COM_OBL_RC_ACT as PX4 v1.15 does it without
        // RC. (ArduPilot's GUID_TIMEOUT is no mode change: GUIDED_NOGPS levels and holds
        // altitude, in `control`.)
        if self.settings.personality == Personality::Px4 {
            if self.mode == FlightMode::Offboard
                && t - self.last_update() > self.params.com_of_loss_t
            {
                match self.params.com_obl_rc_act {
                    // Position / Altitude / Manual: PX4 shows POSCTL, and with no RC in the
                    // loop descends at MPC_LAND_SPEED to the ground, then disarms.
                    0..=2 => {
                        self.set_mode(FlightMode::Position, state);
                        self.no_rc_descent = true;
                    }
                    3 | 4 => self.set_mode(FlightMode::Land, state),
                    5 => self.set_mode(FlightMode::Hold, state),
                    _ => {
                        self.set_mode(FlightMode::Stabilized, state);
                        self.armed = false;
                    }
                }
                self.failsafe_since = Some(t);
            }
            if let (Some(since), FlightMode::Hold) = (self.failsafe_since, self.mode) {
                let hold = self.settings.failsafe_hold_time;
                if hold > 0.0 && t - since >= hold {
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
        let mut out = self.telemetry(t, state);
        if let Some(m) = self.timesync.as_mut().and_then(|r| r.poll(t)) {
            out.push(self.out(m));
        }
        (cmd, out)
    }

    /// Auto-disarm on the ground: LAND once the landing is detected (`disarm_after_land`);
    /// ArduPilot in any other mode with the motors idle (throttle at minimum, no RC),
    /// `DISARM_DELAY` after that (ArduCopter's auto_disarm_check).
    fn auto_disarm(&mut self, t: f64, state: &PlantState) {
        if !self.armed {
            return;
        }
        let delay = if self.mode == FlightMode::Land || self.no_rc_descent {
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
