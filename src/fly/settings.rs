//! `fly`'s settings: the one [`Config`] with its `[fly]` and `[estimator]` sections, loaded
//! from TOML and validated as a whole (units and frames as documented on each section).

use super::config::FlyConfig;
use crate::config::{Config, LoadError};
use crate::estimator::EstimatorConfig;
use crate::validate::ConfigError;

/// Everything `fly` is configured with.
#[derive(Debug, Clone, Default)]
pub struct FlySettings {
    /// Model, limits, controller, references.
    pub config: Config,
    /// `[fly]`.
    pub fly: FlyConfig,
    /// `[estimator]`.
    pub estimator: EstimatorConfig,
}

impl FlySettings {
    /// Load a TOML file holding the sections of [`Config`] plus `[fly]` and `[estimator]`
    /// (each optional, unknown keys rejected), or the defaults; validated either way.
    pub fn load(path: Option<&std::path::Path>) -> Result<FlySettings, LoadError> {
        let Some(path) = path else {
            let s = FlySettings::default();
            s.validate().map_err(|source| LoadError::Invalid {
                path: "<defaults>".into(),
                source,
            })?;
            return Ok(s);
        };
        let name = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| LoadError::Io {
            path: name.clone(),
            source,
        })?;
        Self::from_toml_str(&text, &name)
    }

    /// As [`Self::load`] for several files, later keys overriding earlier ones
    /// ([`Config::load_all`]).
    pub fn load_all(paths: &[std::path::PathBuf]) -> Result<FlySettings, LoadError> {
        if paths.len() < 2 {
            return Self::load(paths.first().map(|p| p.as_path()));
        }
        let names: Vec<String> = paths.iter().map(|p| p.display().to_string()).collect();
        Self::from_config(Config::load_all(paths)?, &crate::config::joined(&names))
    }

    /// Parse and validate TOML text; `name` labels error messages. `[fly]` and
    /// `[estimator]` are sections of the one [`Config`].
    pub fn from_toml_str(text: &str, name: &str) -> Result<FlySettings, LoadError> {
        Self::from_config(Config::from_toml_str(text, name)?, name)
    }

    /// From a loaded config; `name` labels error messages.
    fn from_config(config: Config, name: &str) -> Result<FlySettings, LoadError> {
        let s = FlySettings {
            fly: config.fly.clone(),
            estimator: config.estimator.clone(),
            config,
        };
        s.validate().map_err(|source| LoadError::Invalid {
            path: name.to_string(),
            source,
        })?;
        Ok(s)
    }

    /// Validate every section.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.config.validate()?;
        self.fly
            .validate("fly", &self.config.model, &self.config.limits)?;
        self.estimator.validate("estimator")
    }
}
