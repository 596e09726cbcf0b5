//! Settings of the mocap estimator ([`EstimatorConfig`]), with their defaults and checks.
//!
//! Units are SI. Times are seconds on the ground station's clock.

use crate::validate::{self, ConfigError};
use serde::{Deserialize, Serialize};

/// Which numerical differentiator turns mocap positions into velocities.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Differentiator {
    /// Constant-acceleration Kalman filter per body (white-jerk model). The default: it has
    /// less than half the velocity error of the moving average and no systematic delay.
    Kalman,
    /// The paper's (section 5): finite differences averaged over the last
    /// `moving_average_window` samples; delayed by about (window − 1)/2 sample periods.
    MovingAverage,
    /// Savitzky–Golay: a least-squares quadratic through the last `savitzky_golay_window`
    /// samples, evaluated at the newest (no delay for quadratic motion).
    SavitzkyGolay,
}

/// The cable-length consistency check between the vehicle and the load samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CableCheck {
    /// No check.
    Off,
    /// Always reject |r − r_L| > l + tol (a cable cannot stretch); reject |r − r_L| < l − tol
    /// only while the load track is taut, so that a load resting on the ground (takeoff,
    /// landing) is accepted. The default.
    Auto,
    /// Always require | |r − r_L| − l | ≤ tol (the taut-cable assumption of eq. 13).
    Taut,
}

/// Where the load's state comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LoadSource {
    /// The load's own mocap samples (ATT_POS_MOCAP, system 200, component 2). The default.
    #[default]
    Mocap,
    /// No load measurement: the model-based observer infers the swing from the vehicle's
    /// motion and the commands sent ([`super::observer`]); load samples are ignored.
    Observer,
    /// The payload's own telemetry: GLOBAL_POSITION_INT from `[fly] payload_system_id`,
    /// in the vehicle's local NED frame (through its GPS_GLOBAL_ORIGIN or HOME_POSITION),
    /// about 10 Hz and centimetre-grade, fused with the observer (`load_position_sigma`,
    /// default 0.01 m). Mocap load samples are not used.
    Payload,
}

/// The load's position noise assumed for `load_source = "payload"` unless
/// `load_position_sigma` says otherwise [m]: GLOBAL_POSITION_INT's 1e-7° is 1.1 cm.
pub const PAYLOAD_POSITION_SIGMA_M: f64 = 0.01;

/// Settings of [`crate::estimator::Estimator`]. TOML section `[estimator]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EstimatorConfig {
    /// Velocity differentiator: "kalman" (default), "moving_average" (paper section 5) or "savitzky_golay" [-].
    pub differentiator: Differentiator,
    /// Window of the moving-average differentiator [samples]; the paper uses 10.
    pub moving_average_window: usize,
    /// Window of the Savitzky–Golay differentiator [samples].
    pub savitzky_golay_window: usize,
    /// Standard deviation of the mocap position noise per axis, assumed by the filter [m].
    pub position_sigma: f64,
    /// The load's own position noise per axis, where its source differs from the vehicle's (a payload's own GPS: about 0.01); absent: `position_sigma` [m].
    pub load_position_sigma: Option<f64>,
    /// Standard deviation per axis of the velocity an autopilot reports with its pose (`[fly] vehicle_source = "autopilot"`: its EKF's, from the IMU; PX4's EKF2 on forwarded mocap: about 0.07), fused beside the positions; 0: not fused, the velocity differentiated from the positions alone [m/s].
    pub vehicle_velocity_sigma: f64,
    /// Standard deviation of the accelerometer's body x and y specific force as the observer fuses it (noise and vibration; `load_source` "observer" or "payload", from the autopilot's HIGHRES_IMU or SCALED_IMU); 0: not fused [m/s²].
    pub accel_sigma: f64,
    /// White-jerk power spectral density of the vehicle's constant-acceleration model [m²/s⁵]; larger follows faster manoeuvres, smaller smooths more.
    pub vehicle_jerk_psd: f64,
    /// White-jerk power spectral density of the load's constant-acceleration model [m²/s⁵].
    pub load_jerk_psd: f64,
    /// Mahalanobis gate: squared innovation distance d² (χ², 3 dof) above which a sample is rejected [-].
    pub gate_chi2: f64,
    /// Innovations shorter than this are never rejected by the Mahalanobis gate [m].
    pub gate_floor: f64,
    /// Largest attitude change between consecutive vehicle samples, beyond `max_body_rate`·Δt [rad].
    pub attitude_gate: f64,
    /// Largest body rate assumed by the attitude gate [rad/s] (Table 1: π).
    pub max_body_rate: f64,
    /// Cable-length consistency check: "off", "auto" (default) or "taut" [-].
    pub cable_check: CableCheck,
    /// Tolerance of the cable-length check on |r − r_L| against l [m].
    pub cable_tolerance: f64,
    /// Consecutive rejected samples after which a body's track is declared lost [samples].
    pub reinit_after_rejections: u32,
    /// Time since the last accepted sample, while samples keep being rejected, after which
    /// a body's track is declared lost too [s]: at 10 Hz (a payload's own telemetry)
    /// `reinit_after_rejections` samples would take a second, longer than the stale-mocap
    /// failsafe; at 200 Hz the count comes first.
    pub reinit_after_rejected_s: f64,
    /// Gap between accepted samples after which a body's track is re-initialised [s].
    pub reinit_after_gap: f64,
    /// Mutually consistent samples needed to (re)initialise a track [samples].
    pub init_samples: usize,
    /// Largest speed between consecutive samples still called consistent at (re)initialisation [m/s].
    pub init_max_speed: f64,
    /// Position tolerance added to `init_max_speed`·Δt at (re)initialisation [m].
    pub init_tolerance: f64,
    /// Age of a body's newest accepted sample beyond which the estimate is coasting [s].
    pub coast_after: f64,
    /// Age of a body's newest accepted sample beyond which the estimate is stale [s] (the fly failsafe).
    pub stale_after: f64,
    /// Mocap transport delay, used to date samples that carry no mocap timestamp [s].
    pub transport_delay: f64,
    /// Largest amount by which a sample's stamp may lie after its arrival (clock skew) [s].
    pub max_clock_skew: f64,
    /// Samples older than this on arrival are refused [s].
    pub max_sample_age: f64,
    /// Uplink delay: a command sent at t acts on the vehicle from t + command_delay [s].
    pub command_delay: f64,
    /// Forward-predict the state to the apply time with the nonlinear model [-].
    pub predict: bool,
    /// Largest RK4 step of the forward prediction [s].
    pub predict_step: f64,
    /// Longest forward prediction; beyond it the state is held [s].
    pub max_prediction: f64,
    /// Autopilot ATTITUDE rates older than this give way to the last commanded rates [s].
    pub rates_max_age: f64,
    /// Where the load's state comes from: "mocap" (default; its own samples), "observer" (inferred from the vehicle's motion, no load samples) or "payload" (the payload's own GLOBAL_POSITION_INT, fused with the observer) [-].
    pub load_source: LoadSource,
    /// Estimate the state with the model-based observer (an EKF on eq. 19) rather than per-body tracks; always on with load_source = "observer" [-].
    pub model_filter: bool,
    /// Observer: white-noise PSD of the vehicle's body accelerations (unmodelled forces) [m²/s³].
    pub observer_accel_psd: f64,
    /// Observer: white-noise PSD of the Euler rates (the rate loop's tracking error) [rad²/s].
    pub observer_rate_psd: f64,
    /// Observer: white-noise PSD of the load's horizontal accelerations [m²/s³].
    pub observer_load_accel_psd: f64,
    /// Observer: standard deviation of the measured Euler angles [rad].
    pub attitude_sigma: f64,
    /// Observer: standard deviation of the load's position, without a load measurement, when it starts in the air [m].
    pub observer_init_load_sigma: f64,
    /// Observer: the same while the load rests on the ground, i.e. at lift-off (it may lie anywhere the cable reaches) [m].
    pub observer_liftoff_load_sigma: f64,
    /// Observer: time constant of the mean NIS of the vehicle updates [s].
    pub observer_nis_window_s: f64,
    /// Observer: mean NIS per degree of freedom above which it is declared diverged (stale: the failsafe) [-].
    pub observer_nis_limit: f64,
    /// Observer: bias of the vehicle's normalised innovations over the window, in standard deviations of their mean, above which it is declared diverged [-].
    pub observer_bias_limit: f64,
    /// Observer: random-walk PSD of the vertical disturbance acceleration of the vehicle (a thrust gain or mass off the config) [m²/s⁵].
    pub observer_disturbance_psd: f64,
    /// Observer: standard deviation of the vertical disturbance when it starts [m/s²].
    pub observer_disturbance_sigma: f64,
    /// Observer: a disturbance larger than this means the vehicle does not do what is commanded: diverged (stale: the failsafe) [m/s²].
    pub observer_max_disturbance: f64,
    /// A tracked load nearer the vehicle than the cable length l, off the ground, for longer than this means l is wrong: the estimate turns stale (the failsafe) [s].
    pub max_slack_s: f64,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        EstimatorConfig {
            differentiator: Differentiator::Kalman,
            moving_average_window: 10,
            savitzky_golay_window: 32,
            position_sigma: 1e-3,
            load_position_sigma: None,
            vehicle_velocity_sigma: 0.1,
            accel_sigma: 0.0,
            vehicle_jerk_psd: 2.0,
            load_jerk_psd: 5.0,
            gate_chi2: 25.0,
            gate_floor: 0.02,
            attitude_gate: 0.2,
            max_body_rate: std::f64::consts::PI,
            cable_check: CableCheck::Auto,
            cable_tolerance: 0.1,
            reinit_after_rejections: 10,
            reinit_after_rejected_s: 0.2,
            reinit_after_gap: 0.5,
            init_samples: 3,
            init_max_speed: 10.0,
            init_tolerance: 0.01,
            coast_after: 0.05,
            stale_after: 0.2,
            transport_delay: 0.0,
            max_clock_skew: 0.05,
            max_sample_age: 0.5,
            command_delay: 0.0,
            predict: true,
            predict_step: 0.0025,
            max_prediction: 0.5,
            rates_max_age: 0.1,
            load_source: LoadSource::Mocap,
            model_filter: false,
            observer_accel_psd: 0.01,
            observer_rate_psd: 1e-3,
            observer_load_accel_psd: 0.01,
            attitude_sigma: 2e-3,
            observer_init_load_sigma: 0.05,
            observer_liftoff_load_sigma: 0.2,
            observer_nis_window_s: 1.0,
            observer_nis_limit: 10.0,
            observer_bias_limit: 8.0,
            observer_disturbance_psd: 0.1,
            observer_disturbance_sigma: 1.0,
            observer_max_disturbance: 5.0,
            max_slack_s: 1.0,
        }
    }
}

/// Largest moving-average or Savitzky–Golay window the fixed-size buffers hold [samples].
pub const MAX_MOVING_AVERAGE_WINDOW: usize = 64;
/// Largest number of samples a (re)initialisation may require.
pub const MAX_INIT_SAMPLES: usize = 16;

impl EstimatorConfig {
    /// Whether the model-based observer estimates the state (`model_filter`, or implied by
    /// `load_source = "observer"`).
    pub fn uses_observer(&self) -> bool {
        self.model_filter || self.load_source != LoadSource::Mocap
    }

    /// The settings as the load's track sees them: `position_sigma` is the load's.
    pub fn for_load(&self) -> EstimatorConfig {
        EstimatorConfig {
            position_sigma: self.load_position_sigma.unwrap_or(match self.load_source {
                LoadSource::Payload => PAYLOAD_POSITION_SIGMA_M,
                _ => self.position_sigma,
            }),
            ..self.clone()
        }
    }

    /// The observer's noise model.
    pub fn observer_noise(&self) -> super::observer::ObserverNoise {
        super::observer::ObserverNoise {
            accel_psd: self.observer_accel_psd,
            rate_psd: self.observer_rate_psd,
            load_accel_psd: self.observer_load_accel_psd,
            position_sigma: self.position_sigma,
            attitude_sigma: self.attitude_sigma,
            disturbance_psd: self.observer_disturbance_psd,
        }
    }

    /// Check every field; `prefix` is the TOML section name used in messages (e.g. "estimator").
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        let f = |n: &str| {
            if prefix.is_empty() {
                n.to_string()
            } else {
                format!("{prefix}.{n}")
            }
        };
        if !(2..=MAX_MOVING_AVERAGE_WINDOW).contains(&self.moving_average_window) {
            return Err(ConfigError::new(
                f("moving_average_window"),
                self.moving_average_window,
                format!("must be within [2, {MAX_MOVING_AVERAGE_WINDOW}]"),
            ));
        }
        if !(4..=MAX_MOVING_AVERAGE_WINDOW).contains(&self.savitzky_golay_window) {
            return Err(ConfigError::new(
                f("savitzky_golay_window"),
                self.savitzky_golay_window,
                format!("must be within [4, {MAX_MOVING_AVERAGE_WINDOW}]"),
            ));
        }
        validate::positive(&f("position_sigma"), self.position_sigma)?;
        if let Some(sg) = self.load_position_sigma {
            validate::within(&f("load_position_sigma"), sg, 1e-6, 10.0)?;
        }
        validate::within(
            &f("vehicle_velocity_sigma"),
            self.vehicle_velocity_sigma,
            0.0,
            10.0,
        )?;
        validate::within(&f("accel_sigma"), self.accel_sigma, 0.0, 10.0)?;
        validate::positive(&f("vehicle_jerk_psd"), self.vehicle_jerk_psd)?;
        validate::positive(&f("load_jerk_psd"), self.load_jerk_psd)?;
        validate::positive(&f("gate_chi2"), self.gate_chi2)?;
        validate::non_negative(&f("gate_floor"), self.gate_floor)?;
        validate::within(&f("attitude_gate"), self.attitude_gate, 1e-3, 3.2)?;
        validate::positive(&f("max_body_rate"), self.max_body_rate)?;
        validate::positive(&f("cable_tolerance"), self.cable_tolerance)?;
        if self.reinit_after_rejections == 0 {
            return Err(ConfigError::new(
                f("reinit_after_rejections"),
                0,
                "must be >= 1",
            ));
        }
        validate::within(
            &f("reinit_after_rejected_s"),
            self.reinit_after_rejected_s,
            1e-3,
            10.0,
        )?;
        validate::positive(&f("reinit_after_gap"), self.reinit_after_gap)?;
        if !(2..=MAX_INIT_SAMPLES).contains(&self.init_samples) {
            return Err(ConfigError::new(
                f("init_samples"),
                self.init_samples,
                format!("must be within [2, {MAX_INIT_SAMPLES}] (two samples give a velocity)"),
            ));
        }
        validate::positive(&f("init_max_speed"), self.init_max_speed)?;
        validate::non_negative(&f("init_tolerance"), self.init_tolerance)?;
        validate::positive(&f("coast_after"), self.coast_after)?;
        validate::positive(&f("stale_after"), self.stale_after)?;
        if self.stale_after < self.coast_after {
            return Err(ConfigError::new(
                f("stale_after"),
                self.stale_after,
                format!("must be >= coast_after = {}", self.coast_after),
            ));
        }
        validate::within(&f("transport_delay"), self.transport_delay, 0.0, 1.0)?;
        validate::within(&f("max_clock_skew"), self.max_clock_skew, 0.0, 10.0)?;
        validate::within(&f("max_sample_age"), self.max_sample_age, 1e-3, 10.0)?;
        if self.max_sample_age <= self.transport_delay {
            return Err(ConfigError::new(
                f("max_sample_age"),
                self.max_sample_age,
                format!("must exceed transport_delay = {}", self.transport_delay),
            ));
        }
        validate::within(&f("command_delay"), self.command_delay, 0.0, 1.0)?;
        validate::within(&f("predict_step"), self.predict_step, 1e-4, 0.05)?;
        validate::within(&f("max_prediction"), self.max_prediction, 0.0, 2.0)?;
        validate::positive(&f("rates_max_age"), self.rates_max_age)?;
        validate::within(&f("observer_accel_psd"), self.observer_accel_psd, 1e-9, 1e3)?;
        validate::within(&f("observer_rate_psd"), self.observer_rate_psd, 1e-12, 10.0)?;
        validate::within(
            &f("observer_load_accel_psd"),
            self.observer_load_accel_psd,
            1e-9,
            1e3,
        )?;
        validate::within(&f("attitude_sigma"), self.attitude_sigma, 1e-6, 0.5)?;
        validate::within(
            &f("observer_init_load_sigma"),
            self.observer_init_load_sigma,
            1e-4,
            2.0,
        )?;
        validate::within(
            &f("observer_nis_window_s"),
            self.observer_nis_window_s,
            0.05,
            60.0,
        )?;
        validate::within(&f("observer_nis_limit"), self.observer_nis_limit, 1.5, 1e6)?;
        validate::within(
            &f("observer_bias_limit"),
            self.observer_bias_limit,
            3.0,
            1e9,
        )?;
        validate::within(
            &f("observer_disturbance_psd"),
            self.observer_disturbance_psd,
            1e-9,
            100.0,
        )?;
        validate::within(
            &f("observer_disturbance_sigma"),
            self.observer_disturbance_sigma,
            1e-3,
            20.0,
        )?;
        validate::within(
            &f("observer_max_disturbance"),
            self.observer_max_disturbance,
            0.1,
            100.0,
        )?;
        validate::within(&f("max_slack_s"), self.max_slack_s, 0.1, 60.0)?;
        Ok(())
    }
}
