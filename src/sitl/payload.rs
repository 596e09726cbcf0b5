//! The simulated payload's own telemetry (`[sitl.payload]`): a load that carries a small
//! autopilot of its own and reports its position, as ArduPilot's slung-payload simulation
//! does (SIM_SLUP_*: GLOBAL_POSITION_INT every 100 ms under its own system id, lat/lon in
//! 1e-7°, altitude in mm, velocities in cm/s; see `../shared/ardupilot/README.md`). The
//! autopilot also knows GPS_GLOBAL_ORIGIN, the geodetic origin of its local NED frame, so
//! that a receiver can put the payload into that frame: as ArduCopter, it sends it when
//! asked (MAV_CMD_REQUEST_MESSAGE 49), and only with `origin_hz` > 0 unasked.
//!
//! Samples are the plant's truth at the time they are taken (no noise but MAVLink's own
//! rounding), sent on the vehicle link, as ArduPilot routes them there.

use super::autopilot::{Channel, Outgoing};
use super::plant::PlantState;
use crate::model::geo::{Geodetic, Projection};
use crate::validate::{self, ConfigError};
use mavlink::dialects::ardupilotmega::{
    MavMessage, GLOBAL_POSITION_INT_DATA, GPS_GLOBAL_ORIGIN_DATA,
};
use serde::{Deserialize, Serialize};

/// Settings of the payload's telemetry. TOML section `[sitl.payload]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PayloadTelemetry {
    /// Send the payload's GLOBAL_POSITION_INT (and the autopilot's GPS_GLOBAL_ORIGIN) [-].
    pub enabled: bool,
    /// The payload's system id (ArduPilot's SIM_SLUP_SYSID: 2) [-].
    pub system_id: u8,
    /// The payload's component id (ArduPilot's simulated payload: 35) [-].
    pub component_id: u8,
    /// Rate of GLOBAL_POSITION_INT [Hz] (ArduPilot's: 10).
    pub rate_hz: f64,
    /// The geodetic origin of the local NED frame: latitude [deg], longitude [deg],
    /// altitude above mean sea level [m] (default: ArduPilot's SITL home, CMAC).
    pub origin: [f64; 3],
    /// Rate at which the autopilot sends GPS_GLOBAL_ORIGIN unasked [Hz]; 0 (default): only
    /// when asked, as ArduCopter (which also sends it when the origin is set and on some
    /// mode changes: a controller started later has to ask).
    pub origin_hz: f64,
}

impl Default for PayloadTelemetry {
    fn default() -> Self {
        PayloadTelemetry {
            enabled: false,
            system_id: 2,
            component_id: 35,
            rate_hz: 10.0,
            origin: [-35.363261, 149.165230, 584.0],
            origin_hz: 0.0,
        }
    }
}

impl PayloadTelemetry {
    /// Check every field; `prefix` names the section in messages.
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        let f = |n: &str| format!("{prefix}.{n}");
        validate::within(&f("rate_hz"), self.rate_hz, 0.1, 100.0)?;
        validate::within(&f("origin[0]"), self.origin[0], -89.0, 89.0)?;
        validate::within(&f("origin[1]"), self.origin[1], -180.0, 180.0)?;
        validate::within(&f("origin[2]"), self.origin[2], -500.0, 9000.0)?;
        validate::within(&f("origin_hz"), self.origin_hz, 0.0, 50.0)?;
        Ok(())
    }

    fn origin(&self) -> Geodetic {
        Geodetic {
            lat_deg: self.origin[0],
            lon_deg: self.origin[1],
            alt_m: self.origin[2],
        }
    }
}

/// The payload's scheduler.
#[derive(Debug, Clone)]
pub struct Payload {
    cfg: PayloadTelemetry,
    next: u64,
    next_origin: u64,
}

/// GPS_GLOBAL_ORIGIN for the geodetic origin `o`, at plant time `t` [s].
pub fn gps_global_origin(o: &Geodetic, t: f64) -> MavMessage {
    MavMessage::GPS_GLOBAL_ORIGIN(GPS_GLOBAL_ORIGIN_DATA {
        latitude: e7(o.lat_deg),
        longitude: e7(o.lon_deg),
        altitude: (o.alt_m * 1e3).round() as i32,
        time_usec: super::autopilot::telemetry::time_usec(t),
    })
}

/// Degrees to MAVLink's 1e-7° integers (rounded).
fn e7(deg: f64) -> i32 {
    (deg * 1e7).round() as i32
}

impl Payload {
    /// The autopilot's GPS_GLOBAL_ORIGIN at plant time `t` [s], from (system, component)
    /// `autopilot`; `None` while the payload's telemetry is off (no origin is simulated).
    pub fn origin_message(&self, t: f64, autopilot: (u8, u8)) -> Option<Outgoing> {
        self.origin().map(|o| Outgoing {
            channel: Channel::Vehicle,
            system_id: autopilot.0,
            component_id: autopilot.1,
            msg: gps_global_origin(&o, t),
        })
    }

    /// The simulated local origin, while the payload's telemetry is on.
    pub fn origin(&self) -> Option<Geodetic> {
        self.cfg.enabled.then(|| self.cfg.origin())
    }

    pub fn new(cfg: PayloadTelemetry) -> Self {
        Payload {
            cfg,
            next: 0,
            next_origin: 0,
        }
    }

    /// What is due at plant time `t` [s] with the plant in `st`; `autopilot` = (system,
    /// component) of the autopilot, which sends GPS_GLOBAL_ORIGIN; `projection`: the
    /// simulated autopilot's local frame (its personality's).
    pub fn tick(
        &mut self,
        t: f64,
        st: &PlantState,
        autopilot: (u8, u8),
        projection: Projection,
    ) -> Vec<Outgoing> {
        let mut out = Vec::new();
        if !self.cfg.enabled {
            return out;
        }
        let origin = self.cfg.origin();
        if self.cfg.origin_hz > 0.0 {
            let period = 1.0 / self.cfg.origin_hz;
            if (self.next_origin as f64) * period <= t + 1e-9 {
                while (self.next_origin as f64) * period <= t + 1e-9 {
                    self.next_origin += 1;
                }
                out.extend(self.origin_message(t, autopilot));
            }
        }
        let period = 1.0 / self.cfg.rate_hz;
        if (self.next as f64) * period > t + 1e-9 {
            return out;
        }
        while (self.next as f64) * period <= t + 1e-9 {
            self.next += 1;
        }
        let g = projection.geodetic(&origin, &st.r_load);
        let cm = |v: f64| (v * 100.0).round().clamp(-32767.0, 32767.0) as i16;
        let height = -st.r_load.z;
        out.push(Outgoing {
            channel: Channel::Vehicle,
            system_id: self.cfg.system_id,
            component_id: self.cfg.component_id,
            msg: MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
                time_boot_ms: (t.max(0.0) * 1e3).round() as u32,
                lat: e7(g.lat_deg),
                lon: e7(g.lon_deg),
                alt: (g.alt_m * 1e3).round() as i32,
                relative_alt: (height * 1e3).round() as i32,
                vx: cm(st.v_load.x),
                vy: cm(st.v_load.y),
                vz: cm(st.v_load.z),
                hdg: u16::MAX,
            }),
        });
        out
    }
}
