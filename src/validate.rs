//! Validation helpers shared by every settings struct: one error type that names the
//! offending field, its value and the rule it broke. This module imports nothing from the
//! rest of the crate, so every layer may use it.

use thiserror::Error;

/// A settings value that failed validation.
#[derive(Debug, Clone, PartialEq, Error)]
#[error("config `{field}` = {value}: {reason}")]
pub struct ConfigError {
    /// Dotted path of the field, as it is spelt in the TOML file (e.g. `model.cable_length`).
    pub field: String,
    /// The value found, formatted.
    pub value: String,
    /// The rule it broke, including the limit.
    pub reason: String,
}

impl ConfigError {
    pub fn new(field: impl Into<String>, value: impl ToString, reason: impl Into<String>) -> Self {
        ConfigError {
            field: field.into(),
            value: value.to_string(),
            reason: reason.into(),
        }
    }
}

/// `v` must be finite.
pub fn finite(field: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(ConfigError::new(field, v, "must be a finite number"))
    }
}

/// `v` must be finite and > 0.
pub fn positive(field: &str, v: f64) -> Result<(), ConfigError> {
    finite(field, v)?;
    if v > 0.0 {
        Ok(())
    } else {
        Err(ConfigError::new(field, v, "must be > 0"))
    }
}

/// `v` must be finite and ≥ 0.
pub fn non_negative(field: &str, v: f64) -> Result<(), ConfigError> {
    finite(field, v)?;
    if v >= 0.0 {
        Ok(())
    } else {
        Err(ConfigError::new(field, v, "must be >= 0"))
    }
}

/// `v` must be finite and within `[lo, hi]`.
pub fn within(field: &str, v: f64, lo: f64, hi: f64) -> Result<(), ConfigError> {
    finite(field, v)?;
    if (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(ConfigError::new(
            field,
            v,
            format!("must be within [{lo}, {hi}]"),
        ))
    }
}

/// Every entry of `v` must be finite and ≥ 0; the field is named with its index.
pub fn non_negative_all(field: &str, v: &[f64]) -> Result<(), ConfigError> {
    for (i, x) in v.iter().enumerate() {
        non_negative(&format!("{field}[{i}]"), *x)?;
    }
    Ok(())
}
