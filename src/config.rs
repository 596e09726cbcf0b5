//! The whole configuration file: one TOML document with a section per subsystem. Every
//! section is `Default` (the paper's values), rejects unknown keys, and is validated with
//! an error that names the field, the value and the rule. `config/default.toml` is the
//! documented copy of `Config::default()`.

use crate::estimator::EstimatorConfig;
use crate::fly::config::{FlyConfig, ZIntegratorConfig};
use crate::model::{Limits, Params};
use crate::mpc::{ControllerConfig, FigureEight, Hover};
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
    /// The z integrator of section 5.1 in parallel to the controller; off by default in
    /// `sim`, as in the paper's simulation (on by default in `fly`).
    pub z_integrator: ZIntegratorConfig,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            plant_rate_hz: 400.0,
            thrust_factor: 1.0,
            z_integrator: ZIntegratorConfig {
                enabled: false,
                ..ZIntegratorConfig::default()
            },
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
