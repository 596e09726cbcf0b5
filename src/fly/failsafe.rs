//! The failsafe rules of `slung fly`, each a pure test on one tick's observation:
//!
//! | rule | trigger | response (in [`super::sequencer`]) |
//! |---|---|---|
//! | stale mocap | newest vehicle or load sample older than `mocap_max_age_s` | autopilot hold, then land after `failsafe_hold_s` |
//! | link lost | no autopilot HEARTBEAT within `session.link_timeout_s` | recorded; autopilot land requested (and repeated) |
//! | solver | `max_consecutive_fallbacks` consecutive ticks on the last-resort fallback (the MPC's LQR, after `fallback_plan_s` of failed solves) or without a command | hold via the LQR at the current position, then autopilot land |
//! | geofence | vehicle outside Table 1 z bounds or the configured xy box | autopilot hold, then land |
//!
//! Positions NED [m]; ages [s].

use super::config::FlyConfig;
use crate::model::Limits;
use nalgebra::Vector3;
use std::fmt;

/// Why a failsafe fired.
#[derive(Debug, Clone, PartialEq)]
pub enum FailsafeReason {
    /// No fresh mocap sample of `body` for `age_s`.
    StaleMocap { body: &'static str, age_s: f64 },
    /// No autopilot heartbeat for `silent_s`.
    LinkLost { silent_s: f64 },
    /// `n` consecutive solver fallbacks.
    SolverFallbacks { n: u32 },
    /// The vehicle left the geofence.
    Geofence { position: [f64; 3], rule: String },
}

impl fmt::Display for FailsafeReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            FailsafeReason::StaleMocap { body, age_s } => {
                write!(f, "stale mocap: no {body} sample for {age_s:.3} s")
            }
            FailsafeReason::LinkLost { silent_s } => {
                write!(f, "link lost: no autopilot heartbeat for {silent_s:.2} s")
            }
            FailsafeReason::SolverFallbacks { n } => {
                write!(f, "solver: {n} consecutive fallbacks")
            }
            FailsafeReason::Geofence { position, rule } => write!(
                f,
                "geofence: vehicle at ({:.2}, {:.2}, {:.2}) m NED, {rule}",
                position[0], position[1], position[2]
            ),
        }
    }
}

/// What the failsafes look at, one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FailsafeInput {
    /// Age of the newest vehicle mocap sample [s] (∞ if none).
    pub vehicle_age_s: f64,
    /// Age of the newest load mocap sample [s] (∞ if none).
    pub load_age_s: f64,
    /// Seconds since the last autopilot heartbeat.
    pub heartbeat_age_s: f64,
    /// The link timeout [s].
    pub link_timeout_s: f64,
    /// The last tick ran on the last-resort fallback (or had no command).
    pub fallback: bool,
    /// Vehicle position, NED [m].
    pub position: Vector3<f64>,
}

/// The failsafe monitor: the rules plus the one counter they need.
#[derive(Debug, Clone, Default)]
pub struct Failsafes {
    consecutive_fallbacks: u32,
}

impl Failsafes {
    /// A monitor with no history.
    pub fn new() -> Self {
        Self::default()
    }

    /// Consecutive fallbacks so far.
    pub fn consecutive_fallbacks(&self) -> u32 {
        self.consecutive_fallbacks
    }

    /// Evaluate the rules, in order of severity (link, mocap, geofence, solver). Call once
    /// per controller tick.
    pub fn check(
        &mut self,
        cfg: &FlyConfig,
        limits: &Limits,
        i: &FailsafeInput,
    ) -> Option<FailsafeReason> {
        if i.fallback {
            self.consecutive_fallbacks += 1;
        } else {
            self.consecutive_fallbacks = 0;
        }
        if !(i.heartbeat_age_s.is_finite() && i.heartbeat_age_s <= i.link_timeout_s) {
            return Some(FailsafeReason::LinkLost {
                silent_s: i.heartbeat_age_s,
            });
        }
        for (body, age) in [("vehicle", i.vehicle_age_s), ("load", i.load_age_s)] {
            if !(age.is_finite() && age <= cfg.mocap_max_age_s) {
                return Some(FailsafeReason::StaleMocap { body, age_s: age });
            }
        }
        if let Some(rule) = geofence_violation(cfg, limits, &i.position) {
            return Some(FailsafeReason::Geofence {
                position: [i.position.x, i.position.y, i.position.z],
                rule,
            });
        }
        if self.consecutive_fallbacks >= cfg.max_consecutive_fallbacks {
            return Some(FailsafeReason::SolverFallbacks {
                n: self.consecutive_fallbacks,
            });
        }
        None
    }
}

/// The geofence rule broken by `p` (NED [m]), if any: Table 1's z range and the xy box.
pub fn geofence_violation(cfg: &FlyConfig, limits: &Limits, p: &Vector3<f64>) -> Option<String> {
    if !p.iter().all(|v| v.is_finite()) {
        return Some("position is not finite".into());
    }
    if p.z < limits.z_min {
        return Some(format!(
            "z < z_min = {} m (height above {} m, Table 1)",
            limits.z_min, -limits.z_min
        ));
    }
    if p.z > limits.z_max + 0.05 {
        return Some(format!(
            "z > z_max = {} m (below the ground, Table 1)",
            limits.z_max
        ));
    }
    let [x0, x1] = cfg.geofence_x_m;
    let [y0, y1] = cfg.geofence_y_m;
    if p.x < x0 || p.x > x1 {
        return Some(format!("x outside geofence_x_m [{x0}, {x1}]"));
    }
    if p.y < y0 || p.y > y1 {
        return Some(format!("y outside geofence_y_m [{y0}, {y1}]"));
    }
    None
}
