//! The simulated autopilot's configuration (`[sitl.autopilot]`): ids, thrust model,
//! failsafe timing, ArduPilot's parameters, and the telemetry rates.

use super::modes::Personality;
use crate::link::session::ardupilot::radss_from_cdss;
use crate::link::thrust::ThrustModel;
use crate::validate::{self, ConfigError};
use serde::{Deserialize, Serialize};

/// Telemetry stream rates [Hz]; 0 turns a stream off, and an absent field takes the
/// personality's default (PX4: HEARTBEAT 1, SYS_STATUS 1, ATTITUDE 50, LOCAL_POSITION_NED
/// 30, ODOMETRY 30; ArduPilot: HEARTBEAT 1, SYS_STATUS 1, ATTITUDE 10, LOCAL_POSITION_NED
/// and ODOMETRY off until requested). SET_MESSAGE_INTERVAL (and, ArduPilot,
/// REQUEST_DATA_STREAM) change them at run time.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StreamRates {
    /// HEARTBEAT [Hz].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub heartbeat_hz: Option<f64>,
    /// SYS_STATUS [Hz].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sys_status_hz: Option<f64>,
    /// ATTITUDE [Hz].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub attitude_hz: Option<f64>,
    /// LOCAL_POSITION_NED [Hz].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub local_position_hz: Option<f64>,
    /// ODOMETRY [Hz].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub odometry_hz: Option<f64>,
    /// ATT_POS_MOCAP of vehicle and load, each [Hz] (default: the mocap's own rate).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mocap_hz: Option<f64>,
    /// The accelerometer [Hz]: HIGHRES_IMU (PX4) or SCALED_IMU (ArduPilot), the plant's
    /// specific force (default: off until requested; PX4 itself streams HIGHRES_IMU at
    /// 50 Hz on its onboard link).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub imu_hz: Option<f64>,
}

/// Stream rates [Hz] with every default filled in for a personality (0 = off).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ResolvedRates {
    pub heartbeat_hz: f64,
    pub sys_status_hz: f64,
    pub attitude_hz: f64,
    pub local_position_hz: f64,
    pub odometry_hz: f64,
    pub mocap_hz: f64,
    pub imu_hz: f64,
}

impl ResolvedRates {
    /// The rates an autopilot of `personality` streams without a request.
    pub fn default_for(personality: Personality) -> Self {
        match personality {
            Personality::Px4 => ResolvedRates {
                heartbeat_hz: 1.0,
                sys_status_hz: 1.0,
                attitude_hz: 50.0,
                local_position_hz: 30.0,
                odometry_hz: 30.0,
                mocap_hz: 200.0,
                imu_hz: 0.0,
            },
            // ArduPilot's SITL without a request: about 10 Hz of ATTITUDE, no
            // LOCAL_POSITION_NED, no ODOMETRY (/work/shared/ardupilot/README.md).
            Personality::Ardupilot => ResolvedRates {
                heartbeat_hz: 1.0,
                sys_status_hz: 1.0,
                attitude_hz: 10.0,
                local_position_hz: 0.0,
                odometry_hz: 0.0,
                mocap_hz: 200.0,
                imu_hz: 0.0,
            },
        }
    }
}

impl StreamRates {
    /// These rates, each absent one taken from `personality`'s defaults.
    pub fn resolve(&self, personality: Personality) -> ResolvedRates {
        let d = ResolvedRates::default_for(personality);
        ResolvedRates {
            heartbeat_hz: self.heartbeat_hz.unwrap_or(d.heartbeat_hz),
            sys_status_hz: self.sys_status_hz.unwrap_or(d.sys_status_hz),
            attitude_hz: self.attitude_hz.unwrap_or(d.attitude_hz),
            local_position_hz: self.local_position_hz.unwrap_or(d.local_position_hz),
            odometry_hz: self.odometry_hz.unwrap_or(d.odometry_hz),
            mocap_hz: self.mocap_hz.unwrap_or(d.mocap_hz),
            imu_hz: self.imu_hz.unwrap_or(d.imu_hz),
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
    /// PX4 `COM_OF_LOSS_T`: setpoint gap that triggers the offboard-loss failsafe [s].
    pub offboard_loss_timeout: f64,
    /// PX4: after an offboard loss into Hold (`com_obl_rc_act` = 5), time in hold before
    /// landing; 0 = hold until commanded otherwise, as PX4 does [s].
    pub failsafe_hold_time: f64,
    /// PX4 `COM_OBL_RC_ACT`, the offboard-loss action: 0 Position, 1 Altitude, 2 Manual
    /// (each, without RC, a descent at `mpc_land_speed` to the ground, then disarm: measured
    /// on PX4 v1.15 SIH), 3 Return and 4 Land (land here), 5 Hold, 6 Terminate and 7 Disarm
    /// (motors off) [-] (PX4's default 0).
    pub com_obl_rc_act: u8,
    /// PX4 `MPC_LAND_SPEED`: the no-RC failsafe descent [m/s] (PX4: 0.7).
    pub mpc_land_speed: f64,
    /// PX4 `MPC_THR_HOVER`: reported only (the SITL keeps its `thrust` model); the default
    /// is this SITL's own hover thrust (1.13 kg on 14 N) [-].
    pub mpc_thr_hover: f64,
    /// PX4: how long setpoints must have streamed before OFFBOARD is accepted [s].
    pub offboard_min_stream: f64,
    /// PX4: lowest setpoint rate that counts as a stream [Hz].
    pub offboard_min_rate_hz: f64,
    /// Plant time after start during which the preflight checks fail, as PX4's do while
    /// EKF2 settles (v1.15 SIH: 37–39 s): the heartbeat reports MAV_STATE_UNINIT and ARM is
    /// TEMPORARILY_REJECTED, with PX4's STATUSTEXT "Arming denied: Resolve system health
    /// failures first" (ArduPilot: FAILED, "PreArm: ...") [s] (0: ready at once).
    pub preflight_s: f64,
    /// ArduPilot `GUID_OPTIONS` bitmask (ArduPilot's default 0; bit 3 = thrust as thrust).
    pub guid_options: u32,
    /// ArduPilot `GUID_TIMEOUT`: setpoint gap after which GUIDED_NOGPS levels and holds altitude, staying in the mode [s].
    pub guid_timeout: f64,
    /// ArduPilot `ATC_ANGLE_BOOST`: 1 multiplies thrust-as-thrust by 1/cos(tilt), 0 = off [-].
    pub atc_angle_boost: u8,
    /// ArduPilot `ATC_ACCEL_R_MAX` (cdeg/s² on the wire): GUIDED_NOGPS slews its roll-rate target toward the commanded rate at most this fast, 0 = off (ArduPilot's default 110000 cdeg/s², 19.2) [rad/s²].
    pub atc_accel_r_max: f64,
    /// ArduPilot `ATC_ACCEL_P_MAX`: the same for the pitch rate [rad/s²].
    pub atc_accel_p_max: f64,
    /// ArduPilot `MOT_BAT_VOLT_MAX`: thrust-as-thrust is scaled up as the battery sags below it, 0 = off [V].
    pub mot_bat_volt_max: f64,
    /// ArduPilot `MOT_BAT_VOLT_MIN`: lowest voltage the compensation assumes [V].
    pub mot_bat_volt_min: f64,
    /// ArduPilot `MOT_THST_HOVER`: reported only (the SITL keeps its `thrust` model) [-].
    pub mot_thst_hover: f64,
    /// ArduPilot `MOT_THST_EXPO`: enters the voltage compensation's lift_max only (the SITL keeps its `thrust` model) [-].
    pub mot_thst_expo: f64,
    /// ArduPilot `FS_GCS_ENABLE`: reported only (no GCS failsafe is simulated) [-].
    pub fs_gcs_enable: u8,
    /// ArduPilot `PILOT_SPEED_UP`: the pilot's climb rate at full throttle [m/s].
    pub pilot_speed_up: f64,
    /// ArduPilot `PILOT_SPEED_DN`: the pilot's descent rate at zero throttle, 0 = pilot_speed_up [m/s].
    pub pilot_speed_dn: f64,
    /// ArduPilot `DISARM_DELAY`: landed with the throttle at minimum (no RC) this long after land detection → disarm, 0 = never [s].
    pub disarm_delay: f64,
    /// Simulated battery voltage (constant): SYS_STATUS and the voltage compensation [V].
    pub battery_voltage: f64,
    /// Total mass the internal hold/land controller assumes, vehicle plus load [kg].
    pub hold_mass: f64,
    /// Descent speed of the land mode (ArduPilot `LAND_SPEED`) [m/s].
    pub land_speed: f64,
    /// ArduPilot `LAND_SPEED_HIGH`: LAND's descent above `land_alt_low`, 0 = WPNAV_SPEED_DN (1.5 m/s) [m/s].
    pub land_speed_high: f64,
    /// ArduPilot `LAND_ALT_LOW`: height below which LAND descends at `land_speed` [m].
    pub land_alt_low: f64,
    /// Land detector: time on the ground before the landing counts (LAND disarms then) [s].
    pub disarm_after_land: f64,
    /// Telemetry rates; absent fields take the personality's defaults.
    pub rates: StreamRates,
    /// System id of the mocap system [-].
    pub mocap_system_id: u8,
    /// Component id of the vehicle's mocap body [-].
    pub mocap_vehicle_component: u8,
    /// Component id of the load's mocap body [-].
    pub mocap_load_component: u8,
}

/// ArduCopter's default `ATC_ACCEL_R_MAX` and `ATC_ACCEL_P_MAX` [cdeg/s²]
/// (AC_AttitudeControl: `AC_ATTITUDE_CONTROL_ACCEL_RP_MAX_DEFAULT_CDSS`).
pub const ATC_ACCEL_RP_DEFAULT_CDSS: f64 = 110_000.0;
/// The largest `ATC_ACCEL_R_MAX` / `ATC_ACCEL_P_MAX` ArduPilot allows, 180000 cdeg/s² [rad/s²].
pub const ATC_ACCEL_MAX_RADSS: f64 = radss_from_cdss(180_000.0);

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
            failsafe_hold_time: 0.0,
            com_obl_rc_act: 0,
            mpc_land_speed: 0.7,
            mpc_thr_hover: 0.79,
            offboard_min_stream: 1.0,
            offboard_min_rate_hz: 2.0,
            preflight_s: 0.0,
            guid_options: 0,
            guid_timeout: 3.0,
            atc_angle_boost: 1,
            atc_accel_r_max: radss_from_cdss(ATC_ACCEL_RP_DEFAULT_CDSS),
            atc_accel_p_max: radss_from_cdss(ATC_ACCEL_RP_DEFAULT_CDSS),
            // ArduPilot's firmware default is 0, its SITL's copter.parm sets 12.8.
            mot_bat_volt_max: 12.8,
            mot_bat_volt_min: 9.6,
            mot_thst_hover: 0.39,
            mot_thst_expo: 0.65,
            fs_gcs_enable: 0,
            pilot_speed_up: 2.5,
            pilot_speed_dn: 0.0,
            disarm_delay: 10.0,
            battery_voltage: 12.6,
            hold_mass: 1.13,
            land_speed: 0.5,
            land_speed_high: 0.0,
            land_alt_low: 10.0,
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
        if self.com_obl_rc_act > 7 {
            return Err(ConfigError::new(
                f("com_obl_rc_act"),
                self.com_obl_rc_act,
                "must be 0..=7 (PX4 v1.15's offboard-loss actions)",
            ));
        }
        for (n, v, lo, hi) in [
            (
                "offboard_loss_timeout",
                self.offboard_loss_timeout,
                0.05,
                60.0,
            ),
            ("failsafe_hold_time", self.failsafe_hold_time, 0.0, 600.0),
            ("preflight_s", self.preflight_s, 0.0, 600.0),
            ("mpc_land_speed", self.mpc_land_speed, 0.1, 5.0),
            ("mpc_thr_hover", self.mpc_thr_hover, 0.1, 0.8),
            ("offboard_min_stream", self.offboard_min_stream, 0.0, 60.0),
            (
                "offboard_min_rate_hz",
                self.offboard_min_rate_hz,
                0.1,
                1000.0,
            ),
            ("guid_timeout", self.guid_timeout, 0.1, 5.0),
            (
                "atc_accel_r_max",
                self.atc_accel_r_max,
                0.0,
                ATC_ACCEL_MAX_RADSS,
            ),
            (
                "atc_accel_p_max",
                self.atc_accel_p_max,
                0.0,
                ATC_ACCEL_MAX_RADSS,
            ),
            ("mot_bat_volt_max", self.mot_bat_volt_max, 0.0, 100.0),
            ("mot_bat_volt_min", self.mot_bat_volt_min, 0.0, 100.0),
            ("mot_thst_hover", self.mot_thst_hover, 0.125, 0.6875),
            ("mot_thst_expo", self.mot_thst_expo, -1.0, 1.0),
            ("pilot_speed_up", self.pilot_speed_up, 0.5, 10.0),
            ("pilot_speed_dn", self.pilot_speed_dn, 0.0, 10.0),
            ("disarm_delay", self.disarm_delay, 0.0, 127.0),
            ("battery_voltage", self.battery_voltage, 0.0, 60.0),
            ("land_speed", self.land_speed, 0.05, 5.0),
            ("land_speed_high", self.land_speed_high, 0.0, 5.0),
            ("land_alt_low", self.land_alt_low, 1.0, 100.0),
            ("disarm_after_land", self.disarm_after_land, 0.0, 60.0),
        ] {
            validate::within(&f(n), v, lo, hi)?;
        }
        if self.atc_angle_boost > 1 {
            return Err(ConfigError::new(
                f("atc_angle_boost"),
                self.atc_angle_boost,
                "must be 0 (off) or 1 (on)",
            ));
        }
        if self.fs_gcs_enable > 7 {
            return Err(ConfigError::new(
                f("fs_gcs_enable"),
                self.fs_gcs_enable,
                "must be 0..=7 (ArduCopter's FS_GCS_ENABLE values)",
            ));
        }
        validate::positive(&f("hold_mass"), self.hold_mass)?;
        let r = &self.rates;
        for (n, v) in [
            ("heartbeat_hz", r.heartbeat_hz),
            ("sys_status_hz", r.sys_status_hz),
            ("attitude_hz", r.attitude_hz),
            ("local_position_hz", r.local_position_hz),
            ("odometry_hz", r.odometry_hz),
            ("mocap_hz", r.mocap_hz),
            ("imu_hz", r.imu_hz),
        ] {
            if let Some(v) = v {
                validate::within(&format!("{}.{n}", f("rates")), v, 0.0, 1000.0)?;
            }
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

    /// The telemetry rates without a request, for this personality.
    pub fn stream_rates(&self) -> ResolvedRates {
        self.rates.resolve(self.personality)
    }
}
