//! The failsafe rules of `slung fly`, each a pure test on one tick's observation:
//!
//! | rule | trigger | response (in [`super::sequencer`]) |
//! |---|---|---|
//! | stale mocap | newest vehicle or load sample older than `mocap_max_age_s` | autopilot hold, then land after `failsafe_hold_s` |
//! | no estimate | fresh samples of both bodies, but no finite state from them (the model's prediction blew up) | autopilot hold, then land |
//! | estimate | the estimator's [`EstimateFault`]: the load observer diverged, or the configured cable length is wrong (a tracked load hanging nearer than l; an untracked load lifting too low at take-off) | autopilot hold, then land |
//! | link lost | no autopilot HEARTBEAT within `session.link_timeout_s` | recorded; autopilot land requested (and repeated) |
//! | solver | `max_consecutive_fallbacks` consecutive ticks on the last-resort fallback (the MPC's LQR, after `fallback_plan_s` of failed solves) or without a command | hold via the LQR at the current position, then autopilot land |
//! | geofence | vehicle outside Table 1 z bounds or the configured xy box | autopilot hold, then land |
//! | take-off stalled | the load still on the ground `TAKEOFF_STALL_S` (10 s) after the take-off's climb ended | autopilot hold, then land |
//!
//! Positions NED [m]; ages [s].

use super::config::FlyConfig;
use crate::estimator::EstimateFault;
use crate::model::Limits;
use nalgebra::Vector3;
use std::fmt;

/// Why a failsafe fired.
#[derive(Debug, Clone, PartialEq)]
pub enum FailsafeReason {
    /// No fresh mocap sample of `body` for `age_s`.
    StaleMocap { body: &'static str, age_s: f64 },
    /// Samples of both bodies are fresh (newest `vehicle_age_s`, `load_age_s` old), but
    /// the estimator gave no finite state from them.
    NoEstimate { vehicle_age_s: f64, load_age_s: f64 },
    /// Samples arrive, but the estimator says the estimate is not to be flown on.
    Estimate(EstimateFault),
    /// No autopilot heartbeat for `silent_s`.
    LinkLost { silent_s: f64 },
    /// `n` consecutive solver fallbacks.
    SolverFallbacks { n: u32 },
    /// The vehicle left the geofence.
    Geofence { position: [f64; 3], rule: String },
    /// Take-off ended its climb to `top_m` height but the load stayed on the ground for
    /// `seconds`, the vehicle at `height_m` [m].
    TakeoffStalled {
        height_m: f64,
        top_m: f64,
        seconds: f64,
    },
}

impl fmt::Display for FailsafeReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            FailsafeReason::StaleMocap { body, age_s } => {
                write!(f, "stale mocap: no {body} sample for {age_s:.3} s")
            }
            FailsafeReason::NoEstimate {
                vehicle_age_s,
                load_age_s,
            } => write!(
                f,
                "estimate: no finite state from fresh samples (vehicle {vehicle_age_s:.3} s, load \
                 {load_age_s:.3} s old): the model's prediction from them is not finite"
            ),
            FailsafeReason::Estimate(fault) => write!(f, "estimate: {fault}"),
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
            FailsafeReason::TakeoffStalled {
                height_m,
                top_m,
                seconds,
            } => write!(
                f,
                "take-off: the load is still on the ground {seconds:.1} s after the climb to \
                 {top_m:.2} m height (vehicle at {height_m:.2} m): the cable may be longer, the \
                 load heavier or the thrust weaker than the config's ([model] cable_length, \
                 m_l, [fly.thrust]; `slung identify` measures them)"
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
    /// The estimator gave a state this tick.
    pub estimated: bool,
    /// The estimator's fault, if any ([`crate::estimator::Estimate::fault`]).
    pub estimate_fault: Option<EstimateFault>,
    /// Seconds since the last autopilot heartbeat.
    pub heartbeat_age_s: f64,
    /// The link timeout [s].
    pub link_timeout_s: f64,
    /// The last tick ran on the last-resort fallback (or had no command).
    pub fallback: bool,
    /// Vehicle position, NED [m].
    pub position: Vector3<f64>,
    /// z of the ground the vehicle stood on before take-off, NED [m] (`None`: unknown,
    /// or the vehicle was airborne from the start): see [`geofence_violation`].
    pub ground_z: Option<f64>,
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

    /// Evaluate the rules, in order of severity (link, mocap, estimate, geofence, solver).
    /// Call once per controller tick.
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
        if !i.estimated {
            return Some(FailsafeReason::NoEstimate {
                vehicle_age_s: i.vehicle_age_s,
                load_age_s: i.load_age_s,
            });
        }
        if let Some(fault) = i.estimate_fault {
            return Some(FailsafeReason::Estimate(fault));
        }
        if let Some(rule) = geofence_violation(cfg, limits, &i.position, i.ground_z) {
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

/// How far below Table 1's z_max the floor the vehicle stood on may lie [m]: a mocap origin
/// a little above the floor, or a landing spot a little lower than the take-off spot.
pub const GROUND_BELOW_Z_MAX_M: f64 = 0.5;

/// The geofence rule broken by `p` (NED [m]), if any: Table 1's z range and the xy box.
/// The lowest allowed point is 5 cm below the floor, where the floor is z_max or, when the
/// vehicle stood lower before take-off (`ground_z`, by at most [`GROUND_BELOW_Z_MAX_M`]),
/// the ground it stood on: on ArduCopter SITL a vehicle that landed 5 cm below its first
/// take-off point refused the next take-off as "below the ground".
pub fn geofence_violation(
    cfg: &FlyConfig,
    limits: &Limits,
    p: &Vector3<f64>,
    ground_z: Option<f64>,
) -> Option<String> {
    let floor = ground_z
        .filter(|z| z.is_finite())
        .map_or(limits.z_max, |z| {
            z.clamp(limits.z_max, limits.z_max + GROUND_BELOW_Z_MAX_M)
        });
    if !p.iter().all(|v| v.is_finite()) {
        return Some("position is not finite".into());
    }
    if p.z < limits.z_min {
        return Some(format!(
            "z < z_min = {} m (height above {} m, Table 1)",
            limits.z_min, -limits.z_min
        ));
    }
    if p.z > floor + 0.05 {
        return Some(if floor == limits.z_max {
            format!("z > z_max = {} m (below the ground, Table 1)", limits.z_max)
        } else {
            format!("z > {floor:.2} m (below the ground the vehicle stood on)")
        });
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The floor is where the vehicle stood before take-off when that is lower than
    /// Table 1's z_max (a landing spot 5–6 cm below the first take-off point on ArduCopter
    /// SITL), by at most half a metre; never higher than z_max.
    #[test]
    fn the_floor_is_the_ground_the_vehicle_stood_on_within_half_a_metre() {
        let (cfg, limits) = (FlyConfig::default(), Limits::default());
        let at = |z: f64| Vector3::new(0.0, 0.0, z);
        // Without a ground: z_max + 5 cm, as before.
        assert!(geofence_violation(&cfg, &limits, &at(0.04), None).is_none());
        let e = geofence_violation(&cfg, &limits, &at(0.06), None).unwrap();
        assert!(e.contains("z > z_max = 0 m"), "{e}");
        // Stood at +6 cm: it may sit there (and 5 cm lower), not at +12 cm.
        assert!(geofence_violation(&cfg, &limits, &at(0.06), Some(0.06)).is_none());
        assert!(geofence_violation(&cfg, &limits, &at(0.10), Some(0.06)).is_none());
        let e = geofence_violation(&cfg, &limits, &at(0.12), Some(0.06)).unwrap();
        assert!(e.contains("below the ground the vehicle stood on"), "{e}");
        // An absurd ground (a mocap origin 3 m off) loosens the floor by 0.5 m at most.
        assert!(geofence_violation(&cfg, &limits, &at(0.6), Some(3.0)).is_some());
        // Airborne from the start (ground above z_max): the floor stays z_max.
        assert!(geofence_violation(&cfg, &limits, &at(0.06), Some(-1.5)).is_some());
    }
}
