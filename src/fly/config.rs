//! Settings of `slung fly` ([`FlyConfig`], TOML section `[fly]`): the flight sequence, the
//! failsafes, the z integrator, the thrust model, the vehicle session and the mocap ids.
//!
//! Units are SI. Frames: NED inertial (z down, height = −z); times in seconds.

use crate::link::session::{Handover, SessionConfig};
use crate::link::thrust::ThrustModel;
use crate::model::{Limits, Params};
use crate::mpc::OffsetFreeConfig;
use crate::validate::{self, ConfigError};
use serde::{Deserialize, Serialize};

pub use crate::mpc::ZIntegratorConfig;

/// Source of the vehicle's pose in `slung fly`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum VehicleSource {
    /// The motion-capture stream (paper section 5.1).
    Mocap,
    /// The autopilot's own estimate: LOCAL_POSITION_NED with ATTITUDE, or ODOMETRY.
    Autopilot,
}

/// Which clock `slung fly` runs on (see [`super::timebase`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ClockKind {
    /// The monotonic wall clock (a real vehicle).
    #[default]
    Wall,
    /// The autopilot's clock (ATTITUDE `time_boot_ms`): for a SITL running faster or
    /// slower than real time.
    Vehicle,
}

/// When `slung fly` runs a control tick (see [`super::trigger`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TickOn {
    /// On the fixed grid of the control period.
    #[default]
    Clock,
    /// On the arrival of a vehicle sample near the grid time.
    Sample,
}

/// Settings of `slung fly`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FlyConfig {
    /// Speed of every reference ramp (to the first point, back to hover, sideways) [m/s].
    pub ramp_speed_m_s: f64,
    /// Climb speed of the takeoff reference [m/s].
    pub climb_speed_m_s: f64,
    /// Descent speed while lowering the load and landing [m/s].
    pub descent_speed_m_s: f64,
    /// Takeoff climbs vertically until the load hangs this far above the ground, i.e. to a
    /// vehicle height of l + lift_m [m].
    pub lift_m: f64,
    /// A vehicle higher than this with its load hanging is "already airborne": no takeoff [m].
    pub airborne_height_m: f64,
    /// The load is on the ground when its height −z_L is below this [m].
    pub touchdown_height_m: f64,
    /// The cable is slack when |r − r_L| < l − slack_margin_m (or the load is on the ground) [m].
    pub slack_margin_m: f64,
    /// After the load touches down, the vehicle descends this much further so the cable
    /// goes slack before moving sideways [m].
    pub lower_extra_m: f64,
    /// Sideways move after the load touched down, (north, east) NED [m]; |.| ≥ l/2.
    pub sidestep_m: [f64; 2],
    /// The final descent ends at this height; then the autopilot's land mode lands and
    /// disarms [m].
    pub land_height_m: f64,
    /// Hover at the trajectory's first point after the trajectory, before lowering [s].
    pub hover_s: f64,
    /// Hover at the trajectory's first point before starting it, so that the load's swing
    /// from the take-off and the ramp has died out and the trajectory starts from rest, as
    /// the paper's simulation does [s].
    pub settle_s: f64,
    /// Thrust commanded on the ground before takeoff, while waiting for arming [N].
    pub ground_idle_thrust_n: f64,
    /// Failsafe: a vehicle or load mocap sample older than this is stale [s]; shorter gaps
    /// are coasted through on the estimator's model prediction.
    pub mocap_max_age_s: f64,
    /// The mocap system's smallest latency from a pose's `time_usec` to its arrival here
    /// (camera exposure, processing, network) [s]. Mapping the mocap clock onto ours cannot
    /// see a constant latency, so it is subtracted from every mapped stamp and the
    /// estimator predicts over it (0: none known).
    pub mocap_latency_s: f64,
    /// Failsafe: this many consecutive ticks on the last-resort fallback (the MPC's LQR,
    /// after its shifted plan ran out: `controller.fallback_plan_s` of failed solves), or
    /// with no command at all, trigger the LQR hold [-].
    pub max_consecutive_fallbacks: u32,
    /// Failsafe: how long a hold lasts before the land [s].
    pub failsafe_hold_s: f64,
    /// Geofence x range (north), NED [m]; z uses Table 1 (`[limits]`).
    pub geofence_x_m: [f64; 2],
    /// Geofence y range (east), NED [m].
    pub geofence_y_m: [f64; 2],
    /// Where Ctrl-C hands the vehicle: `hold` or `land`.
    pub on_shutdown: Handover,
    /// slung's stops bring the reference to rest along its path at this deceleration: at
    /// the end of the trajectory (before the return to hover) and on Ctrl-C in flight
    /// (before the hand-over). 0: no stop (the return to hover starts at once, and Ctrl-C
    /// hands over moving: ArduCopter's BRAKE then stops at 7.5 m/s²) [m/s²].
    pub stop_decel_m_s2: f64,
    /// After that stop, how long slung holds the point before handing over [s].
    pub shutdown_settle_s: f64,
    /// Longest wait for the hand-over to be confirmed at shutdown (counted from the
    /// request, after the stop) [s].
    pub shutdown_timeout_s: f64,
    /// With `--forward-mocap`: after any hand-over of an armed vehicle (Ctrl-C's hold, a
    /// failsafe's hold or land, the sequence's land), fly goes on forwarding the vehicle's
    /// pose to the autopilot, whose hold or landing may fly on it (PX4's EKF2 with
    /// `EKF2_EV_CTRL`, ArduPilot's external navigation), until the autopilot disarms, the
    /// link is lost, a second Ctrl-C, or this long. 0: forwarding stops at the hand-over
    /// [s].
    pub forward_after_handover_s: f64,
    /// Mocap system id of the tracked bodies [-].
    pub mocap_system_id: u8,
    /// Mocap component id of the vehicle [-].
    pub vehicle_component_id: u8,
    /// Mocap component id of the load [-].
    pub load_component_id: u8,
    /// With `[estimator] load_source = "payload"`: the system id of the payload's own autopilot, whose GLOBAL_POSITION_INT is the load's position (ArduPilot's simulated payload: SIM_SLUP_SYSID, 2) [-].
    pub payload_system_id: u8,
    /// Where the vehicle's pose comes from: `mocap` (ATT_POS_MOCAP / ODOMETRY /
    /// VISION_POSITION_ESTIMATE from the mocap ids, default) or `autopilot` (the
    /// autopilot's LOCAL_POSITION_NED + ATTITUDE, or its ODOMETRY). The load comes from
    /// `[estimator] load_source` [-].
    pub vehicle_source: VehicleSource,
    /// With `vehicle_source = "autopilot"` on PX4: the rate fly asks PX4 to send its pose estimate (ODOMETRY, SET_MESSAGE_INTERVAL at discovery) at; PX4 sends 30 Hz unless asked; 0: not asked. ArduPilot's LOCAL_POSITION_NED is asked at 30 Hz either way [Hz].
    pub autopilot_pose_hz: f64,
    /// fly's clock: `wall` (default; a real vehicle) or `vehicle` (the autopilot's ATTITUDE
    /// `time_boot_ms`, for a sped-up SITL: ticks at 80 Hz of vehicle time). `--lockstep`
    /// overrides both [-].
    pub clock: ClockKind,
    /// When a control tick runs: `clock` (default; on the fixed 80 Hz grid, where a sample
    /// waits up to a period for its tick) or `sample` (on the arrival of a vehicle sample
    /// within half a period of the grid time, see [`super::trigger`]: the command answers
    /// the newest measurement at once, at the price of jittered intervals). Lockstep
    /// ignores it [-].
    pub tick_on: TickOn,
    /// Solve each tick's QP ahead, once the previous tick is sent, on the state the
    /// estimator predicts for the tick, and only correct that command when the tick's
    /// sample comes, through the MPC's stage-0 feedback gain ([`crate::mpc::ahead`]): the
    /// setpoint then leaves a few tens of µs after the sample, not a solve (≈ 1 ms) later.
    /// A tick whose reference segment (other than one hold for another) or cable state
    /// changed since, or whose ahead solve failed, solves afresh. Off by default (each tick solves after its
    /// sample, as the paper's loop); best with `tick_on = "sample"` [-].
    pub solve_ahead: bool,
    /// NAMED_VALUE_FLOAT telemetry rate (swing angle, solve time, tracking error) [Hz].
    pub telemetry_rate_hz: f64,
    /// Terminal status line rate [Hz].
    pub status_rate_hz: f64,
    /// The z integrator of section 5.1 (off by default: the disturbance observer below
    /// takes its place; on, it adds its correction to the observer's shifted thrust).
    pub z_integrator: ZIntegratorConfig,
    /// Offset-free control (on by default): a disturbance observer whose estimate shifts
    /// the controller's target, so that a steady wind or a thrust gain off the config
    /// leaves no offset ([`crate::mpc::offset_free`]).
    pub offset_free: OffsetFreeConfig,
    /// Newtons → normalised thrust on the wire.
    pub thrust: ThrustModel,
    /// The vehicle session (heartbeats, modes, acks).
    pub session: SessionConfig,
}

impl Default for FlyConfig {
    fn default() -> Self {
        FlyConfig {
            ramp_speed_m_s: 0.5,
            climb_speed_m_s: 0.4,
            descent_speed_m_s: 0.3,
            lift_m: 0.4,
            airborne_height_m: 0.3,
            touchdown_height_m: 0.05,
            slack_margin_m: 0.05,
            lower_extra_m: 0.4,
            sidestep_m: [0.0, 0.7],
            land_height_m: 0.25,
            hover_s: 3.0,
            settle_s: 3.0,
            ground_idle_thrust_n: 0.0,
            mocap_max_age_s: 0.5,
            mocap_latency_s: 0.0,
            max_consecutive_fallbacks: 8,
            failsafe_hold_s: 3.0,
            geofence_x_m: [-3.5, 3.5],
            geofence_y_m: [-3.5, 3.5],
            on_shutdown: Handover::Hold,
            stop_decel_m_s2: 1.0,
            shutdown_settle_s: 1.0,
            shutdown_timeout_s: 3.0,
            forward_after_handover_s: 120.0,
            mocap_system_id: 200,
            vehicle_component_id: 1,
            load_component_id: 2,
            payload_system_id: 2,
            vehicle_source: VehicleSource::Mocap,
            autopilot_pose_hz: 100.0,
            clock: ClockKind::Wall,
            tick_on: TickOn::Clock,
            solve_ahead: false,
            telemetry_rate_hz: 10.0,
            status_rate_hz: 2.0,
            z_integrator: ZIntegratorConfig {
                enabled: false,
                ..ZIntegratorConfig::default()
            },
            offset_free: OffsetFreeConfig::default(),
            thrust: ThrustModel::default(),
            session: SessionConfig::default(),
        }
    }
}

impl FlyConfig {
    /// Check every field and the consistency with the model and the envelope; `prefix` is
    /// the TOML section name.
    pub fn validate(
        &self,
        prefix: &str,
        params: &Params,
        limits: &Limits,
    ) -> Result<(), ConfigError> {
        let f = |n: &str| format!("{prefix}.{n}");
        validate::within(&f("ramp_speed_m_s"), self.ramp_speed_m_s, 0.01, 3.0)?;
        validate::within(&f("climb_speed_m_s"), self.climb_speed_m_s, 0.01, 2.0)?;
        validate::within(&f("descent_speed_m_s"), self.descent_speed_m_s, 0.01, 1.0)?;
        validate::within(&f("lift_m"), self.lift_m, 0.05, 3.0)?;
        validate::positive(&f("airborne_height_m"), self.airborne_height_m)?;
        validate::positive(&f("touchdown_height_m"), self.touchdown_height_m)?;
        validate::within(
            &f("slack_margin_m"),
            self.slack_margin_m,
            0.0,
            0.5 * params.cable_length,
        )?;
        validate::within(
            &f("lower_extra_m"),
            self.lower_extra_m,
            0.0,
            params.cable_length,
        )?;
        let side = (self.sidestep_m[0].powi(2) + self.sidestep_m[1].powi(2)).sqrt();
        validate::finite(&f("sidestep_m[0]"), self.sidestep_m[0])?;
        validate::finite(&f("sidestep_m[1]"), self.sidestep_m[1])?;
        if side < 0.5 * params.cable_length {
            return Err(ConfigError::new(
                f("sidestep_m"),
                format!("{:?}", self.sidestep_m),
                format!(
                    "must move at least l/2 = {} m so the vehicle does not land on the load",
                    0.5 * params.cable_length
                ),
            ));
        }
        validate::within(&f("land_height_m"), self.land_height_m, 0.05, 2.0)?;
        validate::non_negative(&f("hover_s"), self.hover_s)?;
        validate::within(&f("settle_s"), self.settle_s, 0.0, 60.0)?;
        validate::within(
            &f("ground_idle_thrust_n"),
            self.ground_idle_thrust_n,
            limits.thrust_min,
            0.5 * params.hover_thrust(),
        )?;
        validate::within(&f("mocap_max_age_s"), self.mocap_max_age_s, 0.01, 5.0)?;
        validate::within(&f("mocap_latency_s"), self.mocap_latency_s, 0.0, 0.5)?;
        validate::within(&f("autopilot_pose_hz"), self.autopilot_pose_hz, 0.0, 500.0)?;
        if self.max_consecutive_fallbacks == 0 {
            return Err(ConfigError::new(
                f("max_consecutive_fallbacks"),
                0,
                "must be >= 1",
            ));
        }
        validate::within(&f("failsafe_hold_s"), self.failsafe_hold_s, 0.0, 60.0)?;
        for (name, r) in [
            ("geofence_x_m", self.geofence_x_m),
            ("geofence_y_m", self.geofence_y_m),
        ] {
            validate::finite(&f(&format!("{name}[0]")), r[0])?;
            validate::finite(&f(&format!("{name}[1]")), r[1])?;
            if r[0] >= r[1] {
                return Err(ConfigError::new(
                    f(name),
                    format!("{r:?}"),
                    "needs min < max",
                ));
            }
        }
        validate::within(&f("stop_decel_m_s2"), self.stop_decel_m_s2, 0.0, 5.0)?;
        if self.stop_decel_m_s2 > 0.0 && self.stop_decel_m_s2 < 0.2 {
            return Err(ConfigError::new(
                f("stop_decel_m_s2"),
                self.stop_decel_m_s2,
                "must be 0 (hand over at once) or at least 0.2 m/s² (a stop of at most 5 s)",
            ));
        }
        validate::within(&f("shutdown_settle_s"), self.shutdown_settle_s, 0.0, 10.0)?;
        validate::within(&f("shutdown_timeout_s"), self.shutdown_timeout_s, 0.1, 60.0)?;
        validate::within(
            &f("forward_after_handover_s"),
            self.forward_after_handover_s,
            0.0,
            3600.0,
        )?;
        if self.vehicle_component_id == self.load_component_id {
            return Err(ConfigError::new(
                f("load_component_id"),
                self.load_component_id,
                "must differ from vehicle_component_id",
            ));
        }
        validate::within(&f("telemetry_rate_hz"), self.telemetry_rate_hz, 0.1, 50.0)?;
        validate::within(&f("status_rate_hz"), self.status_rate_hz, 0.1, 20.0)?;
        self.z_integrator.validate(&f("z_integrator"))?;
        self.offset_free.validate(&f("offset_free"))?;
        self.thrust.validate(&f("thrust"))?;
        if self.thrust.max_thrust_n() < limits.thrust_max - 1e-9 {
            return Err(ConfigError::new(
                f("thrust.max_thrust_n"),
                self.thrust.max_thrust_n(),
                format!(
                    "must be >= limits.thrust_max = {} N, or commanded thrusts clip",
                    limits.thrust_max
                ),
            ));
        }
        self.session.validate(&f("session"))?;
        Ok(())
    }
}
