//! The vehicle session: a pure state machine (time in, decoded messages in, messages to send
//! out; no sockets, no clock) that discovers the autopilot, keeps the GCS heartbeat going,
//! puts the vehicle into the offboard mode of its family, arms it only when told to, and
//! hands it back to the autopilot's hold or land mode. Owns the rules of section "The
//! vehicle session" of the fly issue:
//!
//! - **Discovery**: the first HEARTBEAT from a PX4 (`MAV_AUTOPILOT_PX4` = 12) or ArduPilot
//!   (`MAV_AUTOPILOT_ARDUPILOTMEGA` = 3) flight controller fixes the target (sysid, compid);
//!   afterwards every message from another system id is ignored.
//! - **PX4**: setpoints must have streamed for ≥ `px4_prestream_s` before
//!   `MAV_CMD_DO_SET_MODE` (param1 = 1 custom, param2 = 6 OFFBOARD); confirmed by a
//!   COMMAND_ACK ACCEPTED **and** a HEARTBEAT whose `custom_mode` main mode (bits 16–23) is 6.
//!   TEMPORARILY_REJECTED is retried `max_tries` times with exponential backoff.
//! - **ArduPilot**: PARAM_REQUEST_READ of [`ardupilot::ENGAGE_PARAMS`], one after the
//!   other, each judged by [`ardupilot::judge`]: unless `GUID_OPTIONS` has bit 3 (value 8,
//!   "thrust as thrust") the session refuses (ArduPilot would read our thrust as a climb
//!   rate), likewise unless `ATC_ANGLE_BOOST` and `MOT_BAT_VOLT_MAX` are 0 (thrust scaled on
//!   its way to the motors); `MOT_THST_HOVER` is cross-checked against the configured hover
//!   thrust, `GUID_TIMEOUT` reported (a warning above [`GUID_TIMEOUT_WARN_S`]), and
//!   `ATC_ACCEL_R_MAX` / `ATC_ACCEL_P_MAX` warned about unless 0 (input shaping slews the
//!   body rates slung commands); ATTITUDE and
//!   LOCAL_POSITION_NED are requested at discovery ([`TELEMETRY_REQUEST`]; both families
//!   have their rates measured, ArduPilot after discovery, PX4 once armed; ArduPilot falls back once to REQUEST_DATA_STREAM where
//!   SET_MESSAGE_INTERVAL is refused or falls short, then a warning under
//!   [`MIN_ATTITUDE_HZ`]); then
//!   DO_SET_MODE GUIDED_NOGPS (custom mode 20), confirmed by ACK and heartbeat.
//! - **Arming**: `MAV_CMD_COMPONENT_ARM_DISARM` is sent only when [`SessionOptions::arm`] is
//!   true. Without it the session waits for someone else (the pilot) to arm.
//! - **Commands** wait for their ACK with a timeout; failures end in
//!   [`SessionState::Failed`] with a message in words, e.g. "PX4 rejected OFFBOARD:
//!   temporarily rejected after 5 tries".
//! - **Hand-over**: PX4 AUTO.LOITER (main 4, sub 3) / AUTO.LAND (main 4, sub 6); ArduPilot
//!   BRAKE (17, default) or LOITER (5, only with an RC in the loop: see [`ArduPilotHold`])
//!   / LAND (9). A refused hold falls back to land, and so does a temporarily rejected one
//!   (PX4 without a global position).
//!
//! Times are seconds on the caller's monotonic clock.

use super::dialect::{MavCmd, MavResult};
use super::messages::{
    self, AutopilotKind, HeartbeatInfo, Inbound, ParamEncoding, Target, COPTER_MODE_BRAKE,
    COPTER_MODE_GUIDED_NOGPS, COPTER_MODE_LAND, PX4_MAIN_MODE_AUTO, PX4_MAIN_MODE_OFFBOARD,
    PX4_SUB_MODE_AUTO_LAND, PX4_SUB_MODE_AUTO_LOITER,
};
use super::MavMessage;
use crate::validate::{self, ConfigError};
use serde::{Deserialize, Serialize};

/// ArduCopter LOITER mode number.
pub const COPTER_MODE_LOITER: u32 = 5;
/// What the session asks ArduPilot to stream at engage: (message id, rate [Hz]). ATTITUDE
/// gives the estimator the body rates; LOCAL_POSITION_NED is the vehicle's position with
/// `vehicle_source = "autopilot"`.
pub const TELEMETRY_REQUEST: [(u32, f64); 2] = [(30, 50.0), (32, 30.0)];
/// The accelerometer message asked of PX4 ([`SessionOptions::imu_hz`]): HIGHRES_IMU.
pub const IMU_MESSAGE_PX4: u32 = 105;
/// The pose message asked of PX4 ([`SessionOptions::pose_hz`]): ODOMETRY, which PX4
/// streams at 30 Hz on its onboard link unless asked.
pub const POSE_MESSAGE_PX4: u32 = 331;
/// The accelerometer message asked of ArduPilot: SCALED_IMU (its RAW_IMU, in the
/// raw-sensor stream, is in the sensor's own units by the message's definition).
pub const IMU_MESSAGE_ARDUPILOT: u32 = 26;
/// The window over which the telemetry rates are measured [s]: after discovery (ArduPilot) or
/// once armed (PX4).
pub const RATE_WINDOW_S: (f64, f64) = (1.0, 3.0);
/// An ATTITUDE rate below this is warned about [Hz].
pub const MIN_ATTITUDE_HZ: f64 = 40.0;
pub mod ardupilot;
pub mod px4;
pub mod readiness;

use ardupilot::Verdict;
pub use ardupilot::{GUID_OPTIONS_THRUST_AS_THRUST, GUID_TIMEOUT_WARN_S};
pub use readiness::Said;
use readiness::{Readiness, Words};

/// Which hold mode ArduPilot is handed to.
///
/// ArduCopter's LOITER and ALT_HOLD take their climb rate from the RC throttle stick: with
/// no RC in the loop the throttle reads minimum and "holding" descends at the pilot's full
/// descent rate (measured on ArduCopter 4.7 SITL: 1.9–2.4 m/s, into the ground, three
/// times out of three). BRAKE holds position and altitude without any stick and stays in
/// BRAKE until someone changes the mode, so it is the default. Both need a position
/// estimate (GPS or external navigation in the EKF); where the autopilot refuses the mode,
/// the session falls back to LAND (a descent at `LAND_SPEED`, 0.5 m/s by default).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum ArduPilotHold {
    /// LOITER (5): position hold whose climb rate is the RC throttle stick. Only with an RC
    /// transmitter in the loop and its throttle centred; a warning says so at engage.
    Loiter,
    /// BRAKE (17): stops and holds position and altitude without RC (the default).
    #[default]
    Brake,
}

/// Settings of the session. Times in seconds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SessionConfig {
    /// Our system id in every frame we send [-] (255: a GCS).
    pub gcs_system_id: u8,
    /// Our component id [-] (190: MAV_COMP_ID_MISSIONPLANNER).
    pub gcs_component_id: u8,
    /// Period of our GCS heartbeat [s] (1 Hz).
    pub heartbeat_period_s: f64,
    /// How long a command waits for its COMMAND_ACK (or a parameter for its PARAM_VALUE) [s].
    pub ack_timeout_s: f64,
    /// Attempts of one command before it is reported as failed [-].
    pub max_tries: u32,
    /// Wait before the first retry after TEMPORARILY_REJECTED; doubles with each retry [s].
    pub retry_backoff_s: f64,
    /// Setpoints must have streamed without a gap this long before PX4's OFFBOARD request [s].
    pub px4_prestream_s: f64,
    /// A gap between setpoints longer than this restarts the PX4 pre-stream count [s].
    pub stream_gap_s: f64,
    /// After an accepted mode or arm command, how long the heartbeat has to confirm it [s].
    pub confirm_timeout_s: f64,
    /// No autopilot heartbeat for this long means the link is lost [s] (3.5 s: three
    /// heartbeats of a 1 Hz autopilot lost in a row, so one lost packet is not a landing).
    pub link_timeout_s: f64,
    /// ArduPilot hold mode for a hand-over: `brake` (17, the default: holds without RC) or
    /// `loiter` (5: its climb rate is the RC throttle, so only with an RC in the loop).
    pub ardupilot_hold: ArduPilotHold,
    /// With `--arm`: how long to wait for the autopilot to report itself ready to arm
    /// (HEARTBEAT STANDBY, SYS_STATUS pre-arm healthy), and for TEMPORARILY_REJECTED arms
    /// to be retried, before giving up [s] (PX4 SITL is ready 37–39 s after boot).
    pub ready_timeout_s: f64,
}

impl Default for SessionConfig {
    fn default() -> Self {
        SessionConfig {
            gcs_system_id: 255,
            gcs_component_id: 190,
            heartbeat_period_s: 1.0,
            ack_timeout_s: 1.0,
            max_tries: 5,
            retry_backoff_s: 0.25,
            px4_prestream_s: 1.0,
            stream_gap_s: 0.25,
            confirm_timeout_s: 2.5,
            link_timeout_s: 3.5,
            ardupilot_hold: ArduPilotHold::Brake,
            ready_timeout_s: 120.0,
        }
    }
}

impl SessionConfig {
    /// Check every field; `prefix` is the TOML section name.
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        let f = |n: &str| format!("{prefix}.{n}");
        validate::within(&f("heartbeat_period_s"), self.heartbeat_period_s, 0.05, 5.0)?;
        validate::within(&f("ack_timeout_s"), self.ack_timeout_s, 0.01, 30.0)?;
        if self.max_tries == 0 || self.max_tries > 100 {
            return Err(ConfigError::new(
                f("max_tries"),
                self.max_tries,
                "must be within [1, 100]",
            ));
        }
        validate::within(&f("retry_backoff_s"), self.retry_backoff_s, 0.0, 10.0)?;
        validate::within(&f("px4_prestream_s"), self.px4_prestream_s, 1.0, 30.0)?;
        validate::within(&f("stream_gap_s"), self.stream_gap_s, 0.02, 1.0)?;
        validate::within(&f("confirm_timeout_s"), self.confirm_timeout_s, 0.1, 30.0)?;
        validate::within(&f("link_timeout_s"), self.link_timeout_s, 0.2, 30.0)?;
        validate::within(&f("ready_timeout_s"), self.ready_timeout_s, 0.0, 3600.0)?;
        if self.gcs_system_id == 0 {
            return Err(ConfigError::new(
                f("gcs_system_id"),
                0,
                "must be within [1, 255] (0 is broadcast)",
            ));
        }
        Ok(())
    }
}

/// Choices made on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SessionOptions {
    /// Send MAV_CMD_COMPONENT_ARM_DISARM(arm). Without it the session never arms.
    pub arm: bool,
    /// The normalised hover thrust [0, 1] the thrust model and masses imply, cross-checked
    /// against ArduPilot's `MOT_THST_HOVER` at engage (None: not checked).
    pub hover_thrust: Option<f64>,
    /// Ask the autopilot for its accelerometer at this rate at discovery [Hz]
    /// (SET_MESSAGE_INTERVAL of HIGHRES_IMU, 105, on PX4; SCALED_IMU, 26, on ArduPilot);
    /// `None`: not asked (the observer's `accel_sigma` is 0).
    pub imu_hz: Option<f64>,
    /// Ask PX4 for its own pose estimate (ODOMETRY, 331) at this rate at discovery [Hz]
    /// (SET_MESSAGE_INTERVAL), for `vehicle_source = "autopilot"`. ArduPilot's
    /// LOCAL_POSITION_NED stays at [`TELEMETRY_REQUEST`]'s rate. `None` or 0: not asked.
    pub pose_hz: Option<f64>,
}

/// Where the vehicle is handed to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Handover {
    /// PX4 AUTO.LOITER; ArduPilot LOITER or BRAKE.
    Hold,
    /// PX4 AUTO.LAND; ArduPilot LAND.
    Land,
}

/// What the session is doing.
#[derive(Debug, Clone, PartialEq)]
pub enum SessionState {
    /// No autopilot heartbeat yet.
    Discovering,
    /// Autopilot known; waiting for [`Session::engage`].
    Ready,
    /// PX4: streaming setpoints before the OFFBOARD request (stream start time).
    Prestream,
    /// Reading the engage parameters one by one ([`ardupilot::ENGAGE_PARAMS`],
    /// [`px4::ENGAGE_PARAMS`]).
    CheckingParam,
    /// DO_SET_MODE to the offboard mode sent; waiting for ACK and heartbeat.
    SettingMode,
    /// In offboard mode, waiting for the vehicle to be armed (by us with `arm`, or by the
    /// pilot).
    Arming,
    /// Offboard mode and armed: the controller has the vehicle.
    Active,
    /// The vehicle left offboard mode without our asking (pilot take-over, autopilot
    /// failsafe). The controller no longer has it.
    LostControl(String),
    /// Handing over to hold or land.
    HandingOver(Handover),
    /// Handed over; the autopilot flies.
    HandedOver(Handover),
    /// Something failed; the message says what.
    Failed(String),
}

/// Something worth logging that happened in the session.
#[derive(Debug, Clone, PartialEq)]
pub enum SessionEvent {
    /// The autopilot was discovered.
    Discovered {
        autopilot: AutopilotKind,
        target: Target,
    },
    /// A message in words (mode confirmed, armed, retry, …).
    Info(String),
    /// Something the operator must know before flying (a setting that does not hold, or
    /// an autopilot parameter that works against the controller).
    Warning(String),
    /// The autopilot heartbeat stopped.
    LinkLost { silent_s: f64 },
    /// The heartbeat came back.
    LinkRestored,
    /// The session failed.
    Failed(String),
    /// The autopilot said something (a STATUSTEXT, reassembled).
    Said(Said),
}

/// A command waiting for its ACK.
#[derive(Debug, Clone)]
struct Pending {
    command: MavCmd,
    msg: MavMessage,
    /// Words for messages, e.g. "OFFBOARD".
    label: String,
    tries: u32,
    sent_at: f64,
    /// Some(t): resend at t (after TEMPORARILY_REJECTED).
    retry_at: Option<f64>,
    /// Time the ACK ACCEPTED arrived.
    accepted_at: Option<f64>,
}

/// What the pending command is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Purpose {
    Offboard,
    Arm,
    Disarm,
    Handover(Handover),
}

/// The vehicle session. See the module doc.
#[derive(Debug)]
pub struct Session {
    cfg: SessionConfig,
    opts: SessionOptions,
    state: SessionState,
    autopilot: Option<AutopilotKind>,
    target: Option<Target>,
    last_hb: Option<HeartbeatInfo>,
    last_hb_t: f64,
    link_lost: bool,
    next_gcs_hb: f64,
    stream_start: Option<f64>,
    last_setpoint: Option<f64>,
    pending: Option<(Purpose, Pending)>,
    param_sent_at: f64,
    param_tries: u32,
    /// Index into the family's engage parameters ([`ardupilot::ENGAGE_PARAMS`],
    /// [`px4::ENGAGE_PARAMS`]) of the one being read at engage.
    param_index: usize,
    /// ArduPilot `GUID_TIMEOUT` [s], once read.
    guid_timeout_s: Option<f64>,
    /// The window [s] over which the telemetry rates are measured after engage, and the
    /// ATTITUDE and LOCAL_POSITION_NED counted in it.
    rate_window: Option<(f64, f64)>,
    rate_counts: [u32; 2],
    /// (ATTITUDE, LOCAL_POSITION_NED) rates [Hz], once measured.
    telemetry_hz: Option<[f64; 2]>,
    /// PX4: its engage parameters are being read beside the engagement.
    params_in_background: bool,
    /// ArduPilot: REQUEST_DATA_STREAM has been sent (once at most).
    data_streams_requested: bool,
    outbox: Vec<MavMessage>,
    events: Vec<SessionEvent>,
    disarm_requested: bool,
    /// The autopilot's words (STATUSTEXT) and its readiness reports.
    words: Words,
    readiness: Readiness,
    /// With `--arm`: when the wait for readiness (and for temporarily rejected arms) began.
    arm_wait_since: Option<f64>,
    /// The not-ready reason last reported (reported again only when it changes).
    not_ready_said: Option<String>,
}

fn mav_result_name(r: MavResult) -> &'static str {
    match r {
        MavResult::MAV_RESULT_ACCEPTED => "ACCEPTED",
        MavResult::MAV_RESULT_TEMPORARILY_REJECTED => "TEMPORARILY_REJECTED",
        MavResult::MAV_RESULT_DENIED => "DENIED",
        MavResult::MAV_RESULT_UNSUPPORTED => "UNSUPPORTED",
        MavResult::MAV_RESULT_FAILED => "FAILED",
        MavResult::MAV_RESULT_IN_PROGRESS => "IN_PROGRESS",
        MavResult::MAV_RESULT_CANCELLED => "CANCELLED",
        _ => "UNKNOWN_RESULT",
    }
}

impl Session {
    /// A new session at time `t` [s]; the first GCS heartbeat goes out on the first poll.
    pub fn new(cfg: SessionConfig, opts: SessionOptions, t: f64) -> Self {
        Session {
            cfg,
            opts,
            state: SessionState::Discovering,
            autopilot: None,
            target: None,
            last_hb: None,
            last_hb_t: t,
            link_lost: false,
            next_gcs_hb: t,
            stream_start: None,
            last_setpoint: None,
            pending: None,
            param_sent_at: t,
            param_tries: 0,
            param_index: 0,
            guid_timeout_s: None,
            rate_window: None,
            rate_counts: [0; 2],
            telemetry_hz: None,
            data_streams_requested: false,
            params_in_background: false,
            outbox: Vec::new(),
            events: Vec::new(),
            disarm_requested: false,
            words: Words::default(),
            readiness: Readiness::default(),
            arm_wait_since: None,
            not_ready_said: None,
        }
    }

    /// The settings.
    pub fn config(&self) -> &SessionConfig {
        &self.cfg
    }
    /// The current state.
    pub fn state(&self) -> &SessionState {
        &self.state
    }
    /// The discovered autopilot family.
    pub fn autopilot(&self) -> Option<AutopilotKind> {
        self.autopilot
    }
    /// The discovered autopilot (system, component), the target of everything we send.
    pub fn target(&self) -> Option<Target> {
        self.target
    }
    /// The autopilot's last HEARTBEAT.
    pub fn last_heartbeat(&self) -> Option<&HeartbeatInfo> {
        self.last_hb.as_ref()
    }
    /// Armed, per the last heartbeat.
    pub fn armed(&self) -> bool {
        self.last_hb.as_ref().is_some_and(|h| h.armed)
    }
    /// True when the controller has the vehicle (offboard confirmed and armed).
    pub fn is_active(&self) -> bool {
        self.state == SessionState::Active
    }
    /// True once the state is final for the controller (handed over, failed, lost control).
    pub fn is_finished(&self) -> bool {
        matches!(
            self.state,
            SessionState::HandedOver(_) | SessionState::Failed(_) | SessionState::LostControl(_)
        )
    }
    /// The failure message, if the session failed.
    pub fn failure(&self) -> Option<&str> {
        match &self.state {
            SessionState::Failed(m) => Some(m),
            _ => None,
        }
    }
    /// Seconds since the last autopilot heartbeat at `t`.
    pub fn heartbeat_age(&self, t: f64) -> f64 {
        t - self.last_hb_t
    }
    /// False when no autopilot heartbeat arrived within `link_timeout_s` (after discovery).
    pub fn link_ok(&self, t: f64) -> bool {
        self.target.is_some() && self.heartbeat_age(t) <= self.cfg.link_timeout_s
    }
    /// The mode in words, from the last heartbeat.
    pub fn mode_name(&self) -> String {
        match (&self.last_hb, self.autopilot) {
            (Some(h), Some(AutopilotKind::Px4)) => px4_mode_name(h.custom_mode).to_string(),
            (Some(h), Some(AutopilotKind::ArduPilot)) => {
                messages::copter_mode_name(h.custom_mode).to_string()
            }
            _ => "-".into(),
        }
    }
    /// Take the events since the last call (for logging).
    pub fn take_events(&mut self) -> Vec<SessionEvent> {
        std::mem::take(&mut self.events)
    }

    fn info(&mut self, s: String) {
        self.events.push(SessionEvent::Info(s));
    }

    fn fail(&mut self, s: String) {
        self.events.push(SessionEvent::Failed(s.clone()));
        self.pending = None;
        self.params_in_background = false;
        self.state = SessionState::Failed(s);
    }

    /// Start the engagement: PX4 pre-stream then OFFBOARD, ArduPilot GUID_OPTIONS check then
    /// GUIDED_NOGPS, then arming (with the `arm` option) or waiting for the pilot to arm.
    /// Ignored unless the session is [`SessionState::Ready`].
    pub fn engage(&mut self, t: f64) {
        if self.state != SessionState::Ready {
            return;
        }
        match self.autopilot {
            Some(AutopilotKind::Px4) => {
                self.state = SessionState::Prestream;
                self.info("PX4: streaming setpoints before requesting OFFBOARD".into());
                // The offboard-loss parameters are read meanwhile, one by one; they only
                // advise, so the engagement does not wait for them (on a lossy link each
                // lost answer costs an ack timeout).
                self.params_in_background = true;
                self.param_index = 0;
                self.param_tries = 0;
                self.send_param_request(t);
            }
            Some(AutopilotKind::ArduPilot) => {
                if self.cfg.ardupilot_hold == ArduPilotHold::Loiter {
                    self.events.push(SessionEvent::Warning(
                        "[fly.session] ardupilot_hold = \"loiter\": ArduCopter's LOITER takes its \
                         climb rate from the RC throttle; without an RC transmitter whose throttle \
                         is centred, every hold descends at full rate into the ground. Use \
                         \"brake\" unless a pilot is in the loop"
                            .into(),
                    ));
                }
                self.state = SessionState::CheckingParam;
                self.param_index = 0;
                self.param_tries = 0;
                self.send_param_request(t);
            }
            _ => {}
        }
    }

    /// Hand the vehicle to the autopilot's hold or land mode. Allowed from any state once the
    /// autopilot is known; a land request overrides a hold in progress.
    pub fn hand_over(&mut self, t: f64, to: Handover) {
        let Some(target) = self.target else { return };
        match &self.state {
            SessionState::HandingOver(h) | SessionState::HandedOver(h)
                if *h == to || *h == Handover::Land =>
            {
                return
            }
            _ => {}
        }
        let (msg, label) = self.handover_message(target, to);
        self.state = SessionState::HandingOver(to);
        self.info(format!("handing over to {label}"));
        self.start_command(t, Purpose::Handover(to), msg, label);
    }

    /// Request a disarm (allowed without the `arm` option: disarming is always safe to ask
    /// for; the autopilot refuses it in flight).
    pub fn disarm(&mut self, t: f64) {
        let Some(target) = self.target else { return };
        self.disarm_requested = true;
        if self.pending.is_none() {
            self.start_command(
                t,
                Purpose::Disarm,
                messages::arm_disarm(target, false),
                "DISARM".into(),
            );
        }
    }

    fn handover_message(&self, target: Target, to: Handover) -> (MavMessage, String) {
        match (self.autopilot, to) {
            (Some(AutopilotKind::ArduPilot), Handover::Hold) => {
                let m = match self.cfg.ardupilot_hold {
                    ArduPilotHold::Loiter => COPTER_MODE_LOITER,
                    ArduPilotHold::Brake => COPTER_MODE_BRAKE,
                };
                (
                    messages::ardupilot_set_mode(target, m),
                    messages::copter_mode_name(m).into(),
                )
            }
            (Some(AutopilotKind::ArduPilot), Handover::Land) => (
                messages::ardupilot_set_mode(target, COPTER_MODE_LAND),
                "LAND".into(),
            ),
            (_, Handover::Hold) => (
                messages::px4_set_mode(target, PX4_MAIN_MODE_AUTO, PX4_SUB_MODE_AUTO_LOITER),
                "AUTO.LOITER".into(),
            ),
            (_, Handover::Land) => (
                messages::px4_set_mode(target, PX4_MAIN_MODE_AUTO, PX4_SUB_MODE_AUTO_LAND),
                "AUTO.LAND".into(),
            ),
        }
    }

    /// Tell the session a setpoint was sent at `t` (PX4's pre-stream rule).
    pub fn note_setpoint_sent(&mut self, t: f64) {
        match self.last_setpoint {
            Some(prev) if t - prev <= self.cfg.stream_gap_s => {}
            _ => self.stream_start = Some(t),
        }
        self.last_setpoint = Some(t);
    }

    /// How long setpoints have streamed without a gap, at `t` [s].
    pub fn streamed_for(&self, t: f64) -> f64 {
        match (self.stream_start, self.last_setpoint) {
            (Some(s), Some(l)) if t - l <= self.cfg.stream_gap_s => t - s,
            _ => 0.0,
        }
    }

    fn send_param_request(&mut self, t: f64) {
        let Some(target) = self.target else { return };
        self.param_tries += 1;
        self.param_sent_at = t;
        match messages::param_request_read(target, self.engage_params()[self.param_index]) {
            Ok(m) => self.outbox.push(m),
            Err(e) => self.fail(format!("cannot encode PARAM_REQUEST_READ: {e}")),
        }
    }

    /// The parameters read at engage, per family.
    fn engage_params(&self) -> &'static [&'static str] {
        match self.autopilot {
            Some(AutopilotKind::Px4) => &px4::ENGAGE_PARAMS,
            _ => &ardupilot::ENGAGE_PARAMS,
        }
    }

    /// ArduPilot: the parameters are read; switch to GUIDED_NOGPS.
    fn start_guided_nogps(&mut self, t: f64) {
        if let Some(target) = self.target {
            self.state = SessionState::SettingMode;
            self.start_command(
                t,
                Purpose::Offboard,
                messages::ardupilot_set_mode(target, COPTER_MODE_GUIDED_NOGPS),
                "GUIDED_NOGPS".into(),
            );
        }
    }

    /// Act on the verdict on the parameter being read, then read the next one, or switch
    /// to GUIDED_NOGPS after the last.
    fn on_param_verdict(&mut self, t: f64, verdict: Verdict) {
        match verdict {
            Verdict::Info(m) => self.info(m),
            Verdict::Warn(m) => self.events.push(SessionEvent::Warning(m)),
            // PX4's are read beside the engagement and only advise.
            Verdict::Refuse(m) if self.params_in_background => {
                self.events.push(SessionEvent::Warning(m))
            }
            Verdict::Refuse(m) => return self.fail(m),
        }
        if self.param_index + 1 < self.engage_params().len() {
            self.param_index += 1;
            self.param_tries = 0;
            self.send_param_request(t);
        } else if self.params_in_background {
            self.params_in_background = false;
        } else {
            self.start_guided_nogps(t);
        }
    }

    /// True while a parameter read is outstanding (ArduPilot's engage checks, PX4's
    /// background reads).
    fn reading_params(&self) -> bool {
        self.state == SessionState::CheckingParam || self.params_in_background
    }

    /// ArduPilot, at discovery: ArduCopter streams neither ATTITUDE nor LOCAL_POSITION_NED
    /// until asked (measured on 4.7 SITL: HEARTBEAT only), and with `vehicle_source =
    /// "autopilot"` they are the vehicle's state, which the sequence waits for before it
    /// engages. PX4's onboard link already sends ATTITUDE at ~100 Hz and LOCAL_POSITION_NED
    /// at ~30 Hz, which a request could only lower. The rates are measured from 1 s to 3 s
    /// after.
    fn request_telemetry(&mut self, t: f64, target: Target) {
        for (id, hz) in TELEMETRY_REQUEST {
            self.outbox.push(messages::set_message_interval(
                target,
                id,
                (1e6 / hz).round() as i64,
            ));
        }
        self.rate_window = Some((t + RATE_WINDOW_S.0, t + RATE_WINDOW_S.1));
        self.rate_counts = [0; 2];
        self.info(format!(
            "requested ATTITUDE at {} Hz and LOCAL_POSITION_NED at {} Hz (SET_MESSAGE_INTERVAL)",
            TELEMETRY_REQUEST[0].1, TELEMETRY_REQUEST[1].1
        ));
    }

    /// SET_MESSAGE_INTERVAL of message `id` (named `what` in the log) at `hz`, if asked
    /// (`Some` and > 0).
    fn request_stream(&mut self, target: Target, (id, what): (u32, &str), hz: Option<f64>) {
        if let Some(hz) = hz.filter(|hz| *hz > 0.0) {
            self.outbox.push(messages::set_message_interval(
                target,
                id,
                (1e6 / hz).round() as i64,
            ));
            self.info(format!(
                "requested {what} at {hz} Hz (SET_MESSAGE_INTERVAL)"
            ));
        }
    }

    /// ArduPilot, once: ask for the telemetry with REQUEST_DATA_STREAM instead
    /// ([`ardupilot::DATA_STREAM_FALLBACK`]), and measure the rates again from 1 s to 3 s
    /// after. Returns whether it asked now.
    fn request_data_streams(&mut self, t: f64, why: &str) -> bool {
        let (Some(AutopilotKind::ArduPilot), Some(target)) = (self.autopilot, self.target) else {
            return false;
        };
        if self.data_streams_requested {
            return false;
        }
        self.data_streams_requested = true;
        for (id, hz) in ardupilot::DATA_STREAM_FALLBACK {
            self.outbox
                .push(ardupilot::request_data_stream(target, id, hz));
        }
        self.rate_window = Some((t + RATE_WINDOW_S.0, t + RATE_WINDOW_S.1));
        self.rate_counts = [0; 2];
        self.info(format!(
            "{why}: requested ATTITUDE (EXTRA1) at {} Hz and LOCAL_POSITION_NED (POSITION) at \
             {} Hz with REQUEST_DATA_STREAM instead",
            ardupilot::DATA_STREAM_FALLBACK[0].1,
            ardupilot::DATA_STREAM_FALLBACK[1].1
        ));
        true
    }

    /// The (ATTITUDE, LOCAL_POSITION_NED) rates [Hz] measured from 1 s to 3 s after
    /// discovery (ArduPilot) or arming (PX4)
    /// (None until then).
    pub fn telemetry_hz(&self) -> Option<[f64; 2]> {
        self.telemetry_hz
    }

    /// ArduPilot's `GUID_TIMEOUT` [s] as read at engage (None: not ArduPilot, or unread).
    pub fn guid_timeout_s(&self) -> Option<f64> {
        self.guid_timeout_s
    }

    fn start_command(&mut self, t: f64, purpose: Purpose, msg: MavMessage, label: String) {
        let command = match &msg {
            MavMessage::COMMAND_LONG(d) => d.command,
            _ => MavCmd::MAV_CMD_DO_SET_MODE,
        };
        self.outbox.push(msg.clone());
        self.pending = Some((
            purpose,
            Pending {
                command,
                msg,
                label,
                tries: 1,
                sent_at: t,
                retry_at: None,
                accepted_at: None,
            },
        ));
    }

    fn family(&self) -> &'static str {
        match self.autopilot {
            Some(AutopilotKind::ArduPilot) => "ArduPilot",
            _ => "PX4",
        }
    }

    /// Feed one decoded inbound message received at `t` [s].
    pub fn handle(&mut self, t: f64, msg: &Inbound) {
        match msg {
            Inbound::Heartbeat(h) => self.on_heartbeat(t, h),
            Inbound::Attitude(_) | Inbound::LocalPosition(_) => {
                if let Some((a, b)) = self.rate_window {
                    if t >= a && t < b {
                        let k = matches!(msg, Inbound::LocalPosition(_)) as usize;
                        self.rate_counts[k] = self.rate_counts[k].saturating_add(1);
                    }
                }
            }
            // A refused telemetry request (an accepted one needs nothing: it is not the
            // pending command, which the arm below would otherwise leave untouched).
            Inbound::CommandAck(a)
                if a.command == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL
                    && a.result != MavResult::MAV_RESULT_ACCEPTED =>
            {
                let why = format!(
                    "{} answered SET_MESSAGE_INTERVAL with {}",
                    self.family(),
                    mav_result_name(a.result)
                );
                if !self.request_data_streams(t, &why) && !self.data_streams_requested {
                    self.events.push(SessionEvent::Warning(format!(
                        "{why}: the telemetry rates are the autopilot's own (see the rates \
                         measured after engage)"
                    )));
                }
            }
            Inbound::CommandAck(a) => {
                if self.target.is_none() {
                    return;
                }
                // ACKs carry no sender in the payload; the caller gives us only the target's
                // messages via `handle_from`. Addressed to someone else: ignore.
                if a.target_system != 0 && a.target_system != self.cfg.gcs_system_id {
                    return;
                }
                self.on_ack(t, a.command, a.result);
            }
            Inbound::StatusText(c) => {
                if Some(c.sysid) != self.target.map(|t| t.system) {
                    return;
                }
                if let Some(said) = self.words.push(c) {
                    self.events.push(SessionEvent::Said(said));
                }
            }
            Inbound::SysStatus(st) if Some(st.sysid) == self.target.map(|t| t.system) => {
                self.readiness.on_sys_status(st);
            }
            Inbound::ParamValue(p) => {
                if Some(p.sysid) != self.target.map(|t| t.system) {
                    return;
                }
                let name = self.engage_params()[self.param_index];
                if self.reading_params() && p.name == name {
                    let px4 = self.autopilot == Some(AutopilotKind::Px4);
                    // ArduPilot C-casts integer parameters into the float; PX4 copies the
                    // int32's bytes.
                    let encoding = if px4 {
                        ParamEncoding::Bytewise
                    } else {
                        ParamEncoding::CCast
                    };
                    let v = p
                        .as_int(encoding)
                        .map(|v| v as f64)
                        .or_else(|| p.as_f32().map(f64::from));
                    let verdict = match v {
                        Some(v) if px4 => px4::judge(name, v, self.opts.hover_thrust),
                        Some(v) => {
                            if name == "GUID_TIMEOUT" && v.is_finite() {
                                self.guid_timeout_s = Some(v);
                            }
                            ardupilot::judge(name, v, self.opts.hover_thrust)
                        }
                        None => Verdict::Refuse(format!(
                            "{} {name} has an unreadable value {} (type {:?})",
                            self.family(),
                            p.raw_value,
                            p.param_type
                        )),
                    };
                    self.on_param_verdict(t, verdict);
                }
            }
            _ => {}
        }
    }

    /// Feed one decoded message with its sender's system id: messages from systems other than
    /// the discovered autopilot are ignored (except heartbeats before discovery).
    pub fn handle_from(&mut self, t: f64, sysid: u8, msg: &Inbound) {
        if let Some(target) = self.target {
            if sysid != target.system {
                return;
            }
        } else if !matches!(msg, Inbound::Heartbeat(_)) {
            return;
        }
        self.handle(t, msg);
    }

    fn on_heartbeat(&mut self, t: f64, h: &HeartbeatInfo) {
        match self.target {
            None => {
                if !h.is_autopilot()
                    || !matches!(h.autopilot, AutopilotKind::Px4 | AutopilotKind::ArduPilot)
                {
                    return;
                }
                let target = Target {
                    system: h.sysid,
                    component: h.compid,
                };
                self.target = Some(target);
                self.autopilot = Some(h.autopilot);
                self.events.push(SessionEvent::Discovered {
                    autopilot: h.autopilot,
                    target,
                });
                self.state = SessionState::Ready;
                if h.autopilot == AutopilotKind::ArduPilot {
                    self.request_telemetry(t, target);
                }
                let imu = match h.autopilot {
                    AutopilotKind::Px4 => (IMU_MESSAGE_PX4, "the accelerometer (HIGHRES_IMU)"),
                    _ => (IMU_MESSAGE_ARDUPILOT, "the accelerometer (SCALED_IMU)"),
                };
                self.request_stream(target, imu, self.opts.imu_hz);
                if h.autopilot == AutopilotKind::Px4 {
                    let pose = (POSE_MESSAGE_PX4, "PX4's pose (ODOMETRY)");
                    self.request_stream(target, pose, self.opts.pose_hz);
                }
            }
            Some(target) => {
                if h.sysid != target.system || h.compid != target.component {
                    return;
                }
            }
        }
        self.last_hb_t = t;
        if self.link_lost {
            self.link_lost = false;
            self.events.push(SessionEvent::LinkRestored);
        }
        self.last_hb = Some(h.clone());
        self.check_confirmations(t);
    }

    /// True when the last heartbeat reports the offboard mode of the family (PX4 OFFBOARD,
    /// ArduPilot GUIDED_NOGPS): setpoints act, whether or not the session confirmed it.
    pub fn in_offboard(&self) -> bool {
        self.in_offboard_mode()
    }

    fn in_offboard_mode(&self) -> bool {
        match (&self.last_hb, self.autopilot) {
            (Some(h), Some(AutopilotKind::Px4)) => h.px4_main_mode() == PX4_MAIN_MODE_OFFBOARD,
            (Some(h), Some(AutopilotKind::ArduPilot)) => h.custom_mode == COPTER_MODE_GUIDED_NOGPS,
            _ => false,
        }
    }

    fn in_handover_mode(&self, to: Handover) -> bool {
        let Some(h) = &self.last_hb else { return false };
        match (self.autopilot, to) {
            (Some(AutopilotKind::ArduPilot), Handover::Hold) => {
                h.custom_mode
                    == match self.cfg.ardupilot_hold {
                        ArduPilotHold::Loiter => COPTER_MODE_LOITER,
                        ArduPilotHold::Brake => COPTER_MODE_BRAKE,
                    }
            }
            (Some(AutopilotKind::ArduPilot), Handover::Land) => h.custom_mode == COPTER_MODE_LAND,
            (_, Handover::Hold) => {
                h.px4_main_mode() == PX4_MAIN_MODE_AUTO
                    && h.px4_sub_mode() == PX4_SUB_MODE_AUTO_LOITER
            }
            (_, Handover::Land) => {
                h.px4_main_mode() == PX4_MAIN_MODE_AUTO
                    && h.px4_sub_mode() == PX4_SUB_MODE_AUTO_LAND
            }
        }
    }

    /// Advance states whose confirmation comes from the heartbeat.
    fn check_confirmations(&mut self, t: f64) {
        let accepted = self
            .pending
            .as_ref()
            .is_some_and(|(_, p)| p.accepted_at.is_some());
        match self.state.clone() {
            SessionState::SettingMode if accepted && self.in_offboard_mode() => {
                let label = self
                    .pending
                    .as_ref()
                    .map(|(_, p)| p.label.clone())
                    .unwrap_or_default();
                self.pending = None;
                self.info(format!("{} confirmed {label}", self.family()));
                self.state = SessionState::Arming;
                self.start_arming(t);
            }
            SessionState::Arming if self.armed() => {
                let confirmed = match &self.pending {
                    Some((Purpose::Arm, p)) => p.accepted_at.is_some(),
                    _ => true,
                };
                if confirmed {
                    self.pending = None;
                    self.info("armed: the controller has the vehicle".into());
                    self.state = SessionState::Active;
                    if self.autopilot == Some(AutopilotKind::Px4) && self.telemetry_hz.is_none() {
                        // PX4 sends no ATTITUDE until its preflight checks pass (v1.15
                        // SITL: none for the first 37 s), so its rates are measured once
                        // armed. ArduPilot's window opened at discovery, with its requests.
                        self.rate_window = Some((t + RATE_WINDOW_S.0, t + RATE_WINDOW_S.1));
                        self.rate_counts = [0; 2];
                    }
                }
            }
            SessionState::Active if !self.in_offboard_mode() => {
                let m = format!(
                    "the vehicle left offboard control (now {}): pilot or autopilot took over",
                    self.mode_name()
                );
                self.events.push(SessionEvent::Failed(m.clone()));
                self.state = SessionState::LostControl(m);
            }
            SessionState::Active if !self.armed() => {
                let m = "the vehicle disarmed while under offboard control".to_string();
                self.events.push(SessionEvent::Failed(m.clone()));
                self.state = SessionState::LostControl(m);
            }
            SessionState::HandingOver(to) if accepted && self.in_handover_mode(to) => {
                self.pending = None;
                let label = self.mode_name();
                self.info(format!("handed over: the autopilot flies in {label}"));
                self.state = SessionState::HandedOver(to);
                if self.disarm_requested {
                    if let Some(target) = self.target {
                        self.start_command(
                            t,
                            Purpose::Disarm,
                            messages::arm_disarm(target, false),
                            "DISARM".into(),
                        );
                    }
                }
            }
            _ => {}
        }
    }

    fn start_arming(&mut self, t: f64) {
        if self.armed() {
            self.check_confirmations(t);
            return;
        }
        if self.opts.arm {
            self.arm_wait_since.get_or_insert(t);
            self.try_arm(t);
        } else {
            self.info("waiting for the pilot to arm (no --arm: slung never arms)".into());
        }
    }

    /// With `--arm`, in [`SessionState::Arming`]: send ARM once the autopilot reports itself
    /// ready; until then say why not (each new reason once, with the autopilot's words),
    /// and give up after `ready_timeout_s`.
    fn try_arm(&mut self, t: f64) {
        if self.pending.is_some() || self.armed() {
            return;
        }
        let Some(target) = self.target else { return };
        let since = *self.arm_wait_since.get_or_insert(t);
        match self.readiness.check(self.last_hb.as_ref()) {
            Ok(()) => {
                self.not_ready_said = None;
                self.info("arming (--arm given)".into());
                self.start_command(
                    t,
                    Purpose::Arm,
                    messages::arm_disarm(target, true),
                    "ARM".into(),
                );
            }
            Err(why) if t - since >= self.cfg.ready_timeout_s => {
                let m = format!(
                    "{} was not ready to arm within {:.0} s: {why}{}",
                    self.family(),
                    self.cfg.ready_timeout_s,
                    self.last_words()
                );
                self.fail(m);
            }
            Err(why) => {
                if self.not_ready_said.as_deref() != Some(why.as_str()) {
                    self.info(format!(
                        "waiting for {} to be ready to arm (up to {:.0} s): {why}",
                        self.family(),
                        self.cfg.ready_timeout_s
                    ));
                    self.not_ready_said = Some(why);
                }
            }
        }
    }

    /// "; it said: \"…\"" with the autopilot's last complaint, or nothing.
    fn last_words(&self) -> String {
        match self.words.last_complaint() {
            Some(w) => format!("; {} said: \"{w}\"", self.family()),
            None => String::new(),
        }
    }

    fn on_ack(&mut self, t: f64, command: MavCmd, result: MavResult) {
        let family = self.family();
        let max_tries = self.cfg.max_tries;
        let backoff = self.cfg.retry_backoff_s;
        let arm_until = self.arm_wait_since.map(|s| s + self.cfg.ready_timeout_s);
        let Some((purpose, p)) = self.pending.as_mut() else {
            return;
        };
        if p.command != command || p.accepted_at.is_some() || p.retry_at.is_some() {
            return;
        }
        let purpose = *purpose;
        match result {
            MavResult::MAV_RESULT_ACCEPTED => {
                p.accepted_at = Some(t);
                if purpose == Purpose::Disarm {
                    self.pending = None;
                    self.info("disarm accepted".into());
                    return;
                }
                self.check_confirmations(t);
            }
            MavResult::MAV_RESULT_IN_PROGRESS => {
                p.sent_at = t; // keep waiting
            }
            // ARM: retried for as long as the autopilot may take to get ready.
            MavResult::MAV_RESULT_TEMPORARILY_REJECTED
                if purpose == Purpose::Arm && arm_until.is_some_and(|u| t < u) =>
            {
                let wait = (backoff * 2f64.powi(p.tries.min(8) as i32 - 1)).min(2.0);
                p.retry_at = Some(t + wait);
                let m = format!(
                    "{} temporarily rejected {} (try {}); retrying in {:.2} s, for up to {:.0} s",
                    family,
                    p.label,
                    p.tries,
                    wait,
                    arm_until.unwrap_or(t) - t
                );
                self.info(m);
            }
            // A hold the autopilot cannot take now is not waited for (PX4 v1.15 answers
            // TEMPORARILY_REJECTED, "Switching to Hold is currently not available", where
            // it has no global position, e.g. on vision alone): the retries' backoff would
            // outlast fly's `shutdown_timeout_s`, and the stream would stop with the
            // vehicle still in offboard. It falls back to land at once, as a refusal does.
            MavResult::MAV_RESULT_TEMPORARILY_REJECTED
                if purpose == Purpose::Handover(Handover::Hold) =>
            {
                let m = format!(
                    "{} temporarily rejected {}: the hold is not available now",
                    family, p.label
                ) + &self.last_words();
                self.command_failed(t, purpose, m);
            }
            MavResult::MAV_RESULT_TEMPORARILY_REJECTED if p.tries < max_tries => {
                let wait = backoff * 2f64.powi(p.tries as i32 - 1);
                p.retry_at = Some(t + wait);
                let m = format!(
                    "{} temporarily rejected {} (try {} of {}); retrying in {:.2} s",
                    family, p.label, p.tries, max_tries, wait
                );
                self.info(m);
            }
            r => {
                let m = format!(
                    "{} rejected {}: {} after {} {}",
                    family,
                    p.label,
                    mav_result_name(r),
                    p.tries,
                    if p.tries == 1 { "try" } else { "tries" }
                );
                let m = m + &self.last_words();
                self.command_failed(t, purpose, m);
            }
        }
    }

    fn command_failed(&mut self, t: f64, purpose: Purpose, m: String) {
        self.pending = None;
        match purpose {
            // A refused hold falls back to land: the vehicle must not be left in offboard.
            Purpose::Handover(Handover::Hold) => {
                self.info(format!("{m}; falling back to land"));
                self.state = SessionState::Ready;
                self.hand_over(t, Handover::Land);
            }
            Purpose::Disarm => self.info(m),
            _ => self.fail(m),
        }
    }

    /// Advance timers at `t` [s] and return the messages to send now, each addressed to the
    /// target (the GCS heartbeat is a broadcast).
    pub fn poll(&mut self, t: f64) -> Vec<MavMessage> {
        if t >= self.next_gcs_hb {
            self.outbox.push(messages::gcs_heartbeat());
            // Catch up without a burst after a stall.
            self.next_gcs_hb = (self.next_gcs_hb + self.cfg.heartbeat_period_s)
                .max(t + 0.5 * self.cfg.heartbeat_period_s);
        }
        if self.target.is_some() {
            let age = self.heartbeat_age(t);
            if !self.link_lost && age > self.cfg.link_timeout_s {
                self.link_lost = true;
                self.events.push(SessionEvent::LinkLost { silent_s: age });
            }
        }
        // PX4 pre-stream.
        if self.state == SessionState::Prestream && self.streamed_for(t) >= self.cfg.px4_prestream_s
        {
            if let Some(target) = self.target {
                self.state = SessionState::SettingMode;
                self.info(format!(
                    "PX4: setpoints streamed for {:.2} s, requesting OFFBOARD",
                    self.streamed_for(t)
                ));
                self.start_command(
                    t,
                    Purpose::Offboard,
                    messages::px4_set_mode(target, PX4_MAIN_MODE_OFFBOARD, 0),
                    "OFFBOARD".into(),
                );
            }
        }
        // The telemetry rates, once their window has passed.
        if let Some((a, b)) = self.rate_window {
            if t >= b {
                self.rate_window = None;
                let span = b - a;
                let hz = self.rate_counts.map(|n| n as f64 / span);
                self.telemetry_hz = Some(hz);
                let line = format!(
                    "telemetry from the autopilot: ATTITUDE {:.1} Hz, LOCAL_POSITION_NED {:.1} Hz",
                    hz[0], hz[1]
                );
                if hz[0] < MIN_ATTITUDE_HZ
                    && self.request_data_streams(t, &format!("{line} after SET_MESSAGE_INTERVAL"))
                {
                    // Measured again over a new window.
                } else if hz[0] < MIN_ATTITUDE_HZ {
                    self.events.push(SessionEvent::Warning(format!(
                        "{line}: ATTITUDE under {MIN_ATTITUDE_HZ} Hz, so the estimator takes the \
                         body rates from the commands instead of the gyros"
                    )));
                } else {
                    self.info(line);
                }
            }
        }
        // Parameter read timeout (ArduPilot's engage checks, PX4's background reads).
        if self.reading_params() && t - self.param_sent_at >= self.cfg.ack_timeout_s {
            if self.param_tries >= self.cfg.max_tries {
                let name = self.engage_params()[self.param_index];
                let v = match self.autopilot {
                    Some(AutopilotKind::Px4) => px4::unanswered(name, self.param_tries),
                    _ => ardupilot::unanswered(name, self.param_tries),
                };
                self.on_param_verdict(t, v);
            } else {
                self.send_param_request(t);
            }
        }
        if self.state == SessionState::Arming && self.opts.arm && self.arm_wait_since.is_some() {
            self.try_arm(t);
        }
        self.poll_pending(t);
        std::mem::take(&mut self.outbox)
    }

    fn poll_pending(&mut self, t: f64) {
        let family = self.family();
        let mode = self.mode_name();
        let cfg = self.cfg.clone();
        let Some((purpose, p)) = self.pending.as_mut() else {
            return;
        };
        let purpose = *purpose;
        if let Some(at) = p.retry_at {
            if t >= at {
                p.retry_at = None;
                p.tries += 1;
                p.sent_at = t;
                self.outbox.push(p.msg.clone());
            }
            return;
        }
        if let Some(acc) = p.accepted_at {
            if t - acc > cfg.confirm_timeout_s {
                let m = format!(
                    "{} accepted {} but its heartbeat did not confirm it within {:.1} s (mode {})",
                    family, p.label, cfg.confirm_timeout_s, mode
                );
                self.command_failed(t, purpose, m);
            }
            return;
        }
        if t - p.sent_at >= cfg.ack_timeout_s {
            if p.tries >= cfg.max_tries {
                let m = format!(
                    "{} did not acknowledge {} after {} tries ({:.1} s timeout each)",
                    family, p.label, p.tries, cfg.ack_timeout_s
                );
                self.command_failed(t, purpose, m);
            } else {
                p.tries += 1;
                p.sent_at = t;
                self.outbox.push(p.msg.clone());
            }
        }
    }
}

/// PX4 mode name from a heartbeat's custom_mode.
pub fn px4_mode_name(custom_mode: u32) -> &'static str {
    let main = ((custom_mode >> 16) & 0xFF) as u8;
    let sub = ((custom_mode >> 24) & 0xFF) as u8;
    match (main, sub) {
        (1, _) => "MANUAL",
        (2, _) => "ALTCTL",
        (3, _) => "POSCTL",
        (4, 2) => "AUTO.TAKEOFF",
        (4, 3) => "AUTO.LOITER",
        (4, 4) => "AUTO.MISSION",
        (4, 5) => "AUTO.RTL",
        (4, 6) => "AUTO.LAND",
        (4, _) => "AUTO",
        (5, _) => "ACRO",
        (6, _) => "OFFBOARD",
        (7, _) => "STABILIZED",
        _ => "UNKNOWN",
    }
}
