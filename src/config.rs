//! The whole configuration file: one TOML document with a section per subsystem. Every
//! section is `Default` (the paper's values), rejects unknown keys, and is validated with
//! an error that names the field, the value and the rule. `config/default.toml` is the
//! documented copy of `Config::default()`.

use crate::estimator::EstimatorConfig;
use crate::fly::config::FlyConfig;
use crate::model::{Limits, Params};
use crate::mpc::{ControllerConfig, FigureEight, Hover, OffsetFreeConfig, ZIntegratorConfig};
use crate::sitl::mocap::MocapConfig;
use crate::sitl::vehicle::SitlConfig;
use crate::validate::{self, ConfigError};
use serde::{Deserialize, Serialize};
use std::path::Path;
use thiserror::Error;

/// Settings of the in-process simulation `slung sim`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimConfig {
    /// Integration rate of the nonlinear plant [Hz] (≥ 400; rounded up to a whole number of
    /// RK4 steps per controller tick).
    pub plant_rate_hz: f64,
    /// Thrust miscalibration of the simulated plant: it produces this factor times the
    /// commanded thrust [-] (1 = calibrated, as in the paper's simulation).
    pub thrust_factor: f64,
    /// The plant's own thrust map, `[sim.thrust]`: normalised thrust u ∈ [0, 1] → f_T [N]
    /// (keys as in `[fly.thrust]`). Set, a commanded f_T goes through the controller's
    /// belief `[fly.thrust]` to u, as on the wire, and the plant delivers thrust_factor ×
    /// this map's f_T(u), whatever the belief: the world a layered `identified.toml` cannot
    /// change. Absent: the plant delivers thrust_factor × the commanded f_T.
    pub thrust: Option<crate::link::thrust::ThrustModel>,
    /// Command latency of the simulated plant: a command computed at t acts from t + this
    /// [s] (0 = at once, the paper's simulation; at most 0.5). With `--sensors mocap` the
    /// estimator's `command_delay` is what compensates it.
    pub command_latency_s: f64,
    /// Time constant τ of the plant's first-order low-level rate loop [s]: its FRD body
    /// rates follow the commanded ones as ω̇ = (ω_cmd − ω)/τ (0 = at once, the paper's
    /// simulation; at most 1). `[sitl.plant] rate_time_constant` is the SITL's own.
    pub rate_time_constant_s: f64,
    /// The z integrator of section 5.1 in parallel to the controller; off by default in
    /// `sim`, as in the paper's simulation (off in `fly` too, where the disturbance
    /// observer takes its place).
    pub z_integrator: ZIntegratorConfig,
    /// Offset-free control: the disturbance observer and its target (`[sim.offset_free]`,
    /// [`crate::mpc::offset_free`]); off by default in `sim` (on in `fly`).
    pub offset_free: OffsetFreeConfig,
    /// Steady wind of the simulated plant: the air's velocity, NED [m/s] (where it blows
    /// to). It acts on the load's drag (eq. 12) and on the vehicle's linear drag
    /// (`[sim.plant] vehicle_drag`); none in the controller's model.
    pub wind_ned: [f64; 3],
    /// White-noise PSD of random accelerations on the plant's vehicle body velocity
    /// (u, v, w) [m²/s³] (0 = none, the paper's simulation). With the two below, this is
    /// the process noise the model-based observer assumes (`[estimator] observer_*_psd`),
    /// for checking that its covariance is honest.
    pub accel_noise_psd: f64,
    /// White-noise PSD of random Euler rates on the plant's attitude [rad²/s] (0 = none).
    pub rate_noise_psd: f64,
    /// White-noise PSD of random accelerations on the plant's load (u_L, v_L) [m²/s³] (0 = none).
    pub load_accel_noise_psd: f64,
    /// Seed of the plant's process noise [-].
    pub noise_seed: u64,
    /// Rate of the simulated accelerometer with `--sensors mocap` [Hz] (0 = none): the
    /// plant's specific force, FRD body, fed to the estimator (which fuses it with
    /// `[estimator] accel_sigma` > 0), stamped when it was true. At most the plant's rate.
    pub imu_rate_hz: f64,
    /// White noise on each axis of the simulated accelerometer [m/s²].
    pub imu_sigma: f64,
    /// Constant bias of the simulated accelerometer, FRD body [m/s²].
    pub imu_bias: [f64; 3],
    /// The plant's own physical parameters, `[sim.plant]` (keys as in `[model]`; a key left
    /// out takes Table 3's value): the world the controller and the estimator, which
    /// believe `[model]`, fly in. Absent: the plant is `[model]` exactly.
    pub plant: Option<Params>,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            plant_rate_hz: 400.0,
            thrust_factor: 1.0,
            thrust: None,
            command_latency_s: 0.0,
            rate_time_constant_s: 0.0,
            z_integrator: ZIntegratorConfig {
                enabled: false,
                ..ZIntegratorConfig::default()
            },
            offset_free: OffsetFreeConfig {
                enabled: false,
                ..OffsetFreeConfig::default()
            },
            wind_ned: [0.0; 3],
            accel_noise_psd: 0.0,
            rate_noise_psd: 0.0,
            load_accel_noise_psd: 0.0,
            noise_seed: 7,
            imu_rate_hz: 0.0,
            imu_sigma: 0.05,
            imu_bias: [0.0; 3],
            plant: None,
        }
    }
}

/// The whole configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Physical parameters, Table 3.
    pub model: Params,
    /// Flight envelope, Table 1.
    pub limits: Limits,
    /// Controller, Table 2 and eqs. (37)–(38).
    pub controller: ControllerConfig,
    /// The figure-eight reference, eq. (39).
    pub figure8: FigureEight,
    /// The hover reference.
    pub hover: Hover,
    /// The in-process simulation.
    pub sim: SimConfig,
    /// The mocap estimator.
    pub estimator: EstimatorConfig,
    /// The simulated motion capture of `slung sim --sensors mocap`.
    pub mocap: MocapConfig,
    /// The simulated vehicle of `slung sitl` and `slung demo` (its own plant parameters,
    /// faults, autopilot and mocap).
    pub sitl: SitlConfig,
    /// `slung fly`: sequencer, failsafes, z integrator, thrust model.
    pub fly: FlyConfig,
    /// MAVLink 2 signing of `slung fly` and `slung sitl` (key file, link id, unsigned policy).
    pub signing: crate::link::signing::SigningSettings,
}

/// A configuration file that could not be used.
#[derive(Debug, Error)]
pub enum LoadError {
    #[error("cannot read config file {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("config file {path}: {message}")]
    Syntax { path: String, message: String },
    #[error("config file {path}: {source}")]
    Invalid { path: String, source: ConfigError },
}

impl Config {
    /// Validate every section and their consistency.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.model.validate("model")?;
        self.limits.validate("limits", &self.model)?;
        self.controller.validate("controller")?;
        validate::within(
            "sim.plant_rate_hz",
            self.sim.plant_rate_hz,
            400.0,
            100_000.0,
        )?;
        if let Some(pp) = &self.sim.plant {
            pp.validate("sim.plant")?;
        }
        if let Some(t) = &self.sim.thrust {
            t.validate("sim.thrust")?;
        }
        validate::within(
            "sim.command_latency_s",
            self.sim.command_latency_s,
            0.0,
            0.5,
        )?;
        validate::within(
            "sim.rate_time_constant_s",
            self.sim.rate_time_constant_s,
            0.0,
            1.0,
        )?;
        for (name, v) in [
            ("sim.accel_noise_psd", self.sim.accel_noise_psd),
            ("sim.rate_noise_psd", self.sim.rate_noise_psd),
            ("sim.load_accel_noise_psd", self.sim.load_accel_noise_psd),
        ] {
            validate::within(name, v, 0.0, 10.0)?;
        }
        validate::within(
            "sim.imu_rate_hz",
            self.sim.imu_rate_hz,
            0.0,
            self.sim.plant_rate_hz,
        )?;
        validate::within("sim.imu_sigma", self.sim.imu_sigma, 0.0, 10.0)?;
        for (i, v) in self.sim.imu_bias.iter().enumerate() {
            validate::within(&format!("sim.imu_bias[{i}]"), *v, -5.0, 5.0)?;
        }
        self.sim.offset_free.validate("sim.offset_free")?;
        for (i, v) in self.sim.wind_ned.iter().enumerate() {
            validate::within(&format!("sim.wind_ned[{i}]"), *v, -30.0, 30.0)?;
        }
        validate::positive("figure8.amplitude", self.figure8.amplitude)?;
        validate::finite("figure8.omega", self.figure8.omega)?;
        validate::positive("figure8.ramp_s", self.figure8.ramp_s)?;
        validate::within(
            "figure8.z",
            self.figure8.z,
            self.limits.z_min,
            self.limits.z_max,
        )?;
        validate::finite("figure8.centre[0]", self.figure8.centre[0])?;
        validate::finite("figure8.centre[1]", self.figure8.centre[1])?;
        for (i, v) in self.hover.position.iter().enumerate() {
            validate::finite(&format!("hover.position[{i}]"), *v)?;
        }
        validate::within(
            "hover.position[2]",
            self.hover.position[2],
            self.limits.z_min,
            self.limits.z_max,
        )?;
        validate::finite("hover.yaw", self.hover.yaw)?;
        self.estimator.validate("estimator")?;
        self.mocap.validate("mocap")?;
        self.sitl.validate("sitl")?;
        self.fly.validate("fly", &self.model, &self.limits)?;
        self.signing.validate("signing")?;
        self.validate_consistency()
    }

    /// The rules between sections (each section is valid on its own by now). Every error
    /// names the field, its value, the other setting it conflicts with and that limit.
    fn validate_consistency(&self) -> Result<(), ConfigError> {
        let fence_x = self.fly.geofence_x_m;
        let fence_y = self.fly.geofence_y_m;
        let l = self.model.cable_length;
        // The references must lie inside fly's geofence, or flying them is a geofence
        // failsafe by construction. Eq. (39): x* spans c_x ± a, y* = a sin s cos s spans
        // c_y ± a/2.
        let f8 = &self.figure8;
        let (a, [cx, cy]) = (f8.amplitude, f8.centre);
        if cx - a <= fence_x[0] || cx + a >= fence_x[1] {
            return Err(ConfigError::new(
                "figure8.amplitude",
                a,
                format!(
                    "the figure-eight spans x = [{}, {}] m (centre[0] ± amplitude), which must lie inside fly.geofence_x_m = {fence_x:?}",
                    cx - a,
                    cx + a
                ),
            ));
        }
        if cy - a / 2.0 <= fence_y[0] || cy + a / 2.0 >= fence_y[1] {
            return Err(ConfigError::new(
                "figure8.amplitude",
                a,
                format!(
                    "the figure-eight spans y = [{}, {}] m (centre[1] ± amplitude/2), which must lie inside fly.geofence_y_m = {fence_y:?}",
                    cy - a / 2.0,
                    cy + a / 2.0
                ),
            ));
        }
        let hp = self.hover.position;
        for (i, fence) in [(0, fence_x), (1, fence_y)] {
            if hp[i] <= fence[0] || hp[i] >= fence[1] {
                return Err(ConfigError::new(
                    format!("hover.position[{i}]"),
                    hp[i],
                    format!(
                        "must lie inside fly.geofence_{}_m = {fence:?}",
                        ["x", "y"][i]
                    ),
                ));
            }
        }
        // At a height of l or less the load rests on the ground: the references are flown
        // with the load hanging (the sequencer lowers it on purpose, later).
        for (field, z) in [("figure8.z", f8.z), ("hover.position[2]", hp[2])] {
            if z >= -l {
                return Err(ConfigError::new(
                    field,
                    z,
                    format!(
                        "must be < -model.cable_length = {} m, or the load rests on the ground",
                        -l
                    ),
                ));
            }
        }
        // Mocap rates vs the estimator and fly: a sample period at or beyond
        // `estimator.stale_after` makes the estimate stale between any two samples, and one
        // at or beyond `fly.mocap_max_age_s` trips the stale-mocap failsafe.
        let est = &self.estimator;
        for (field, rate) in [
            ("mocap.rate_hz", self.mocap.rate_hz),
            ("sitl.mocap.rate_hz", self.sitl.mocap.rate_hz),
        ] {
            let period = 1.0 / rate;
            for (other, limit) in [
                ("estimator.stale_after", est.stale_after),
                ("fly.mocap_max_age_s", self.fly.mocap_max_age_s),
            ] {
                if period >= limit {
                    return Err(ConfigError::new(
                        field,
                        rate,
                        format!(
                            "its sample period {period} s must be shorter than {other} = {limit} s (rate > {} Hz)",
                            1.0 / limit
                        ),
                    ));
                }
            }
        }
        // The simulated mocap's samples arrive `latency` + up to `latency_jitter` after their
        // stamp (`slung sim --sensors mocap`); the estimator refuses samples older than
        // `max_sample_age` on arrival, so a longer delay refuses every sample.
        let worst = self.mocap.latency + self.mocap.latency_jitter;
        if worst >= est.max_sample_age {
            return Err(ConfigError::new(
                "mocap.latency",
                self.mocap.latency,
                format!(
                    "latency + latency_jitter = {worst} s must be below estimator.max_sample_age = {} s, or every sample is refused as too old",
                    est.max_sample_age
                ),
            ));
        }
        // Through a dropout the estimator predicts the state forward by at most
        // `max_prediction`; fly coasting longer than that would fly on a frozen state.
        if self.fly.mocap_max_age_s > est.max_prediction {
            return Err(ConfigError::new(
                "fly.mocap_max_age_s",
                self.fly.mocap_max_age_s,
                format!(
                    "must not exceed estimator.max_prediction = {} s: beyond it the estimate is no longer predicted forward and the controller would act on a frozen state",
                    est.max_prediction
                ),
            ));
        }
        // The link is lost after `link_timeout_s` without a heartbeat: it must be longer
        // than the autopilot's heartbeat period, or the link is "lost" between any two.
        let hb = 1.0 / self.sitl.autopilot.stream_rates().heartbeat_hz;
        let lt = self.fly.session.link_timeout_s;
        if lt <= hb {
            return Err(ConfigError::new(
                "fly.session.link_timeout_s",
                lt,
                format!(
                    "must exceed the autopilot's heartbeat period 1/sitl.autopilot.rates.heartbeat_hz = {hb} s"
                ),
            ));
        }
        Ok(())
    }

    /// Parse and validate TOML text; `name` labels error messages.
    pub fn from_toml_str(text: &str, name: &str) -> Result<Config, LoadError> {
        let cfg: Config = toml::from_str(text).map_err(|e| LoadError::Syntax {
            path: name.to_string(),
            message: e.to_string(),
        })?;
        cfg.validate().map_err(|source| LoadError::Invalid {
            path: name.to_string(),
            source,
        })?;
        Ok(cfg)
    }

    /// Read, parse and validate a TOML file.
    pub fn from_file(path: &Path) -> Result<Config, LoadError> {
        let text = std::fs::read_to_string(path).map_err(|source| LoadError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// Several files, each a partial config, in order: a key in a later file overrides the
    /// same key of an earlier one (tables merge key by key; any other value, an array
    /// included, is replaced whole). No file gives the defaults. Errors name the file
    /// (syntax) or the files merged (unknown keys, invalid values). Validated.
    pub fn load_all(paths: &[std::path::PathBuf]) -> Result<Config, LoadError> {
        match paths {
            [] => Self::load(None),
            [one] => Self::from_file(one),
            _ => {
                let mut texts = Vec::with_capacity(paths.len());
                for p in paths {
                    let text = std::fs::read_to_string(p).map_err(|source| LoadError::Io {
                        path: p.display().to_string(),
                        source,
                    })?;
                    texts.push((p.display().to_string(), text));
                }
                Self::from_toml_layers(&texts)
            }
        }
    }

    /// [`Self::load_all`] on texts: (name, TOML text) in order of precedence, lowest first.
    pub fn from_toml_layers(layers: &[(String, String)]) -> Result<Config, LoadError> {
        let mut merged = toml::Table::new();
        for (name, text) in layers {
            let t: toml::Table = toml::from_str(text).map_err(|e| LoadError::Syntax {
                path: name.clone(),
                message: e.to_string(),
            })?;
            merge_table(&mut merged, t);
        }
        let names: Vec<String> = layers.iter().map(|l| l.0.clone()).collect();
        let name = joined(&names);
        let cfg: Config = toml::Value::Table(merged)
            .try_into()
            .map_err(|e: toml::de::Error| LoadError::Syntax {
                path: name.clone(),
                message: e.to_string(),
            })?;
        cfg.validate()
            .map_err(|source| LoadError::Invalid { path: name, source })?;
        Ok(cfg)
    }

    /// The file if given, else the defaults (validated either way).
    pub fn load(path: Option<&Path>) -> Result<Config, LoadError> {
        match path {
            Some(p) => Self::from_file(p),
            None => {
                let c = Config::default();
                c.validate().map_err(|source| LoadError::Invalid {
                    path: "<defaults>".into(),
                    source,
                })?;
                Ok(c)
            }
        }
    }
}

/// How errors name several config files merged in order: "a.toml + b.toml".
pub fn joined(names: &[String]) -> String {
    names.join(" + ")
}

/// Merge `over` into `base`: tables key by key, recursively; every other value replaced.
fn merge_table(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge_table(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}
