//! The whole simulated vehicle as one pure, clock-free object: plant + autopilot + mocap +
//! link faults, and its configuration [`SitlConfig`]. [`Sim::advance_to`] runs the plant in
//! fixed steps of 1/rate_hz and, at every step, delivers the uplink messages that are due,
//! ticks the autopilot (failsafes, plant command, telemetry stamped with that step's plant
//! time), samples the mocap, and queues the outgoing messages through the downlink faults.
//! The async server (`server`) only moves bytes between this and the sockets.
//!
//! Units SI; frames NED inertial and FRD body, as in `plant`.

use super::autopilot::{Autopilot, AutopilotSettings, Channel, Counters, FlightMode, Outgoing};
use super::mocap::{Mocap, MocapConfig};
use super::netsim::{DelayLine, LinkFaults};
use super::plant::{Plant, PlantSettings, PlantState};
use crate::model::{Input, Params};
use crate::validate::{self, ConfigError};
use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::MavHeader;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// Configuration of `slung sitl` (TOML section `[sitl]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SitlConfig {
    /// Physical parameters of the simulated (real) vehicle and load (Table 3), SI.
    pub params: Params,
    /// Plant settings: integration rate, rate loop, wind, drag and thrust faults.
    pub plant: PlantSettings,
    /// Simulated autopilot: personality, ids, thrust model, failsafe, stream rates.
    pub autopilot: AutopilotSettings,
    /// Simulated motion capture: rate, noise, latency, dropouts, outliers, camera volume.
    pub mocap: MocapConfig,
    /// The payload's own telemetry (GLOBAL_POSITION_INT) and the autopilot's
    /// GPS_GLOBAL_ORIGIN; off by default.
    pub payload: super::payload::PayloadTelemetry,
    /// Faults of the vehicle link from the SITL to the GCS (latency, loss).
    pub downlink: LinkFaults,
    /// Faults of the vehicle link from the GCS to the SITL (latency, loss).
    pub uplink: LinkFaults,
    /// Start hovering at `start_position` with the load hanging still (armed, holding
    /// position), instead of standing disarmed on the ground.
    pub start_airborne: bool,
    /// Start position NED [m]: the hover point when airborne; on the ground only x, y count.
    pub start_position: [f64; 3],
    /// On the ground: the load rests this far north of the vehicle's feet [m] (< l).
    pub load_offset: f64,
    /// Plant-clock speed K relative to the wall clock [-] (1 = real time).
    pub speed: f64,
}

impl Default for SitlConfig {
    fn default() -> Self {
        SitlConfig {
            params: Params::default(),
            plant: PlantSettings::default(),
            autopilot: AutopilotSettings::default(),
            mocap: MocapConfig::default(),
            payload: Default::default(),
            downlink: LinkFaults::default(),
            uplink: LinkFaults::default(),
            start_airborne: false,
            start_position: [0.0, 0.0, -1.5],
            load_offset: 0.3,
            speed: 1.0,
        }
    }
}

impl SitlConfig {
    /// Check every field and their consistency; `prefix` is the TOML section name.
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        let f = |n: &str| format!("{prefix}.{n}");
        self.params.validate(&f("params"))?;
        self.plant.validate(&f("plant"))?;
        self.autopilot.validate(&f("autopilot"))?;
        self.mocap.validate(&f("mocap"))?;
        self.payload.validate(&f("payload"))?;
        self.downlink.validate(&f("downlink"))?;
        self.uplink.validate(&f("uplink"))?;
        for (i, v) in self.start_position.iter().enumerate() {
            validate::within(&format!("{}[{i}]", f("start_position")), *v, -1e4, 1e4)?;
        }
        if self.start_airborne && self.start_position[2] > -self.params.cable_length - 0.05 {
            return Err(ConfigError::new(
                f("start_position[2]"),
                self.start_position[2],
                format!(
                    "must be < -(cable_length + 0.05) = {:.2} m so the load hangs clear of the ground",
                    -self.params.cable_length - 0.05
                ),
            ));
        }
        validate::within(
            &f("load_offset"),
            self.load_offset,
            0.0,
            0.99 * self.params.cable_length,
        )?;
        validate::within(&f("speed"), self.speed, 0.01, 100.0)?;
        let hover = self.params.hover_thrust() / self.plant.thrust_factor;
        let f_max = self.autopilot.thrust.max_thrust_n();
        if f_max <= hover {
            return Err(ConfigError::new(
                f("autopilot.thrust.max_thrust_n"),
                f_max,
                format!("must exceed the hover thrust {hover:.2} N (after thrust_factor)"),
            ));
        }
        Ok(())
    }
}

/// A snapshot of the simulated vehicle for metrics and tests.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Snapshot {
    /// Plant time [s].
    pub t: f64,
    /// True plant state (NED/FRD, SI).
    pub state: PlantState,
    /// Plant command applied over the last step: FRD rates [rad/s], thrust [N].
    pub cmd: Input,
    /// Cable tension [N] under `cmd` (0 while slack).
    pub tension: f64,
    pub armed: bool,
    pub mode: FlightMode,
    /// HEARTBEAT custom_mode.
    pub custom_mode: u32,
    pub failsafe: bool,
    pub counters: Counters,
    /// Packets dropped by the simulated link loss (down, up).
    pub dropped: (u64, u64),
    /// PX4's TIMESYNC requests and their answers so far (plant seconds; `None` when
    /// none are sent: ArduPilot, lockstep).
    pub timesync: Option<super::autopilot::TimesyncStats>,
}

/// The simulated vehicle. Pure: time is an input.
#[derive(Debug, Clone)]
pub struct Sim {
    cfg: SitlConfig,
    plant: Plant,
    autopilot: Autopilot,
    mocap: Mocap,
    payload: super::payload::Payload,
    down: DelayLine<Outgoing>,
    up: DelayLine<(MavHeader, MavMessage)>,
    cmd: Input,
    step: u64,
    h: f64,
    /// Plant time from which the next mocap frame may pass the stream interval [s].
    mocap_due: f64,
}

impl Sim {
    /// Build from a configuration (validated, as section `sitl`).
    pub fn new(cfg: SitlConfig) -> Result<Self, ConfigError> {
        cfg.validate("sitl")?;
        let p = cfg.params;
        let r0 = Vector3::from(cfg.start_position);
        let state = if cfg.start_airborne {
            PlantState::hover(&p, r0)
        } else {
            PlantState::on_ground(r0.x, r0.y, cfg.load_offset)
        };
        let mut ap_settings: AutopilotSettings = cfg.autopilot.clone();
        // The mocap stream comes from the mocap simulator, not from the autopilot; the
        // autopilot's mocap stream interval (SET_MESSAGE_INTERVAL 138) only decimates it.
        ap_settings.rates.mocap_hz = Some(cfg.mocap.rate_hz);
        let mut autopilot = Autopilot::new(ap_settings);
        let payload = super::payload::Payload::new(cfg.payload.clone());
        if let Some(o) = payload.origin() {
            autopilot.set_origin(o);
        }
        if cfg.start_airborne {
            autopilot.start_airborne(&state);
        }
        let mut cmd = Input::zeros();
        if cfg.start_airborne {
            cmd[3] = p.hover_thrust() / cfg.plant.thrust_factor;
        }
        Ok(Sim {
            plant: Plant::new(p, cfg.plant.clone(), state),
            mocap: Mocap::new(cfg.mocap.clone())?,
            payload,
            down: DelayLine::new(cfg.downlink.clone()),
            up: DelayLine::new(cfg.uplink.clone()),
            h: 1.0 / cfg.plant.rate_hz,
            cfg,
            autopilot,
            cmd,
            step: 0,
            mocap_due: 0.0,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &SitlConfig {
        &self.cfg
    }
    /// Plant time [s].
    pub fn time(&self) -> f64 {
        self.step as f64 * self.h
    }
    /// The plant.
    pub fn plant(&self) -> &Plant {
        &self.plant
    }
    /// The autopilot.
    pub fn autopilot(&self) -> &Autopilot {
        &self.autopilot
    }

    /// Stop the autopilot's own TIMESYNC requests (lockstep, whose markers they are).
    pub fn stop_timesync_requests(&mut self) {
        self.autopilot.stop_timesync_requests();
    }

    /// A snapshot now.
    pub fn snapshot(&self) -> Snapshot {
        Snapshot {
            t: self.time(),
            state: *self.plant.state(),
            cmd: self.cmd,
            tension: self.plant.tension(&self.cmd),
            armed: self.autopilot.armed(),
            mode: self.autopilot.mode(),
            custom_mode: self.autopilot.custom_mode(),
            failsafe: self.autopilot.in_failsafe(),
            counters: self.autopilot.counters(),
            dropped: (self.down.dropped(), self.up.dropped()),
            timesync: self.autopilot.timesync(),
        }
    }

    /// A message from the GCS arrived now (plant time [`Sim::time`]); it reaches the
    /// autopilot after the uplink's latency, unless the uplink loses it.
    pub fn receive(&mut self, header: MavHeader, msg: MavMessage) {
        let t = self.time();
        self.up.push(t, (header, msg));
    }

    /// Run the plant up to plant time `t` [s] in steps of 1/rate_hz; returns the messages
    /// delivered by then (vehicle link after downlink faults; mocap after its latency),
    /// each stamped with the plant time at which its sample was true.
    pub fn advance_to(&mut self, t: f64) -> Vec<Outgoing> {
        let mut out = Vec::new();
        while self.time() + self.h <= t + 1e-12 {
            self.one_step(&mut out);
        }
        out
    }

    fn one_step(&mut self, out: &mut Vec<Outgoing>) {
        let t = self.time();
        let state = *self.plant.state();
        while let Some((hdr, msg)) = self.up.pop_due(t) {
            for o in self.autopilot.handle(t, &hdr, &msg, &state) {
                if o.channel == Channel::Vehicle {
                    self.down.push(t, o);
                }
            }
        }
        let (cmd, telemetry) = self.autopilot.tick(t, &state);
        for o in telemetry {
            if o.channel == Channel::Vehicle {
                self.down.push(t, o);
            }
        }
        let ap_ids = (
            self.cfg.autopilot.system_id,
            self.cfg.autopilot.component_id,
        );
        let projection = match self.cfg.autopilot.personality {
            super::autopilot::modes::Personality::Px4 => crate::model::geo::Projection::Px4,
            super::autopilot::modes::Personality::Ardupilot => {
                crate::model::geo::Projection::ArduPilot
            }
        };
        for o in self.payload.tick(t, &state, ap_ids, projection) {
            self.down.push(t, o);
        }
        self.mocap.observe(t, &state.r, &state.euler, &state.r_load);
        while let Some(fr) = self.mocap.poll(t) {
            let Some(us) = fr.time_usec() else { continue };
            // SET_MESSAGE_INTERVAL(ATT_POS_MOCAP): off, or at most one frame per interval.
            let Some(iv) = self.autopilot.stream_interval(138) else {
                continue;
            };
            if fr.t_true + 1e-9 < self.mocap_due {
                continue;
            }
            self.mocap_due = fr.t_true + iv;
            let ap = &self.cfg.autopilot;
            if let Some(v) = fr.vehicle {
                out.extend(mocap_msg(
                    ap.mocap_system_id,
                    ap.mocap_vehicle_component,
                    us,
                    &v.position,
                    v.quaternion,
                ));
            }
            if let Some(l) = fr.load {
                out.extend(mocap_msg(
                    ap.mocap_system_id,
                    ap.mocap_load_component,
                    us,
                    &l,
                    [1.0, 0.0, 0.0, 0.0],
                ));
            }
        }
        while let Some(o) = self.down.pop_due(t) {
            out.push(o);
        }
        self.cmd = cmd;
        self.plant.step(self.h, &cmd);
        self.step += 1;
    }
}

/// ATT_POS_MOCAP of one body from (`sys`, `comp`), stamped `us` [µs of plant time], NED
/// position `r` [m] and quaternion `q` (w, x, y, z); `None` if the encoder refuses it
/// (non-finite or absurd values never leave).
pub fn mocap_msg(sys: u8, comp: u8, us: u64, r: &Vector3<f64>, q: [f64; 4]) -> Option<Outgoing> {
    crate::link::messages::att_pos_mocap(us, q, [r.x, r.y, r.z])
        .ok()
        .map(|msg| Outgoing {
            channel: Channel::Mocap,
            system_id: sys,
            component_id: comp,
            msg,
        })
}
