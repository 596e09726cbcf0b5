//! `slung sim --tlog FILE`: the simulated flight written as a MAVLink telemetry log with
//! what `slung identify` reads from a real one, so that an identification flight can be
//! flown and identified without a network: the mocap poses the controller was fed
//! (ATT_POS_MOCAP from `[fly] mocap_system_id`, the vehicle's and the load's components),
//! the setpoints it sent (SET_ATTITUDE_TARGET from `[fly.session]`'s GCS id: FRD body
//! rates [rad/s] and the thrust normalised by `[fly.thrust]`, clamped to Table 1 as `fly`
//! clamps them) and the plant's measured attitude and FRD body rates (ATTITUDE from
//! system 1, component 1, as an autopilot sends them).
//!
//! **Clocks.** ATT_POS_MOCAP's `time_usec` is the sample's stamp on the simulated clock
//! (its delivery time where `[mocap] stamped = false`); the setpoints' and ATTITUDE's
//! `time_boot_ms` are the tick's simulated time. Records are written in the order a
//! ground station would have logged them (a pose when it was delivered, then the tick's
//! attitude and setpoint), dated [`EPOCH_US`] plus the simulated time, not the wall clock
//! (the same flight writes the same bytes; a solve that overran its time budget and fell
//! back makes another flight). No HEARTBEAT is written: the simulated vehicle
//! obeys every setpoint, and identify takes every span as obeyed.
//!
//! Positions NED [m], attitudes FRD body → NED. A value the encoders refuse (a diverged
//! plant beyond the messages' ranges) leaves its record out, counted in
//! [`SimTlog::skipped`]; the first write error stops the writing and is returned by
//! [`SimTlog::finish`].

use crate::config::Config;
use crate::link::frame::encode_v2_into;
use crate::link::messages::{self, Target};
use crate::link::thrust::ThrustModel;
use crate::link::tlog::TlogWriter;
use crate::link::{MavHeader, MavMessage};
use crate::model::{Input, Limits};
use nalgebra::Vector3;
use std::io::{self, Write};

/// The records' dates: 2026-01-01T00:00:00Z in µs since the Unix epoch, plus the
/// simulated time (a plausible tlog date that does not depend on when the run was made).
pub const EPOCH_US: u64 = 1_767_225_600_000_000;

/// The simulated autopilot's ids (system 1, MAV_COMP_ID_AUTOPILOT1).
const AUTOPILOT: Target = Target {
    system: 1,
    component: 1,
};

/// Which sender a record is from (one sequence counter each).
#[derive(Clone, Copy)]
enum Sender {
    MocapVehicle,
    MocapLoad,
    Gcs,
    Autopilot,
}

/// The writer of a simulated flight's tlog (see the module doc).
pub struct SimTlog<W: Write> {
    out: TlogWriter<W>,
    /// (system, component) per [`Sender`].
    ids: [(u8, u8); 4],
    seq: [u8; 4],
    thrust: ThrustModel,
    limits: Limits,
    frame: Vec<u8>,
    skipped: u64,
    error: Option<io::Error>,
}

impl<W: Write> SimTlog<W> {
    /// A writer on `w` with `cfg`'s ids (`[fly]`, `[fly.session]`), thrust model
    /// (`[fly.thrust]`) and limits (`[limits]`).
    pub fn new(w: W, cfg: &Config) -> Self {
        let f = &cfg.fly;
        let s = &f.session;
        SimTlog {
            out: TlogWriter::new(w),
            ids: [
                (f.mocap_system_id, f.vehicle_component_id),
                (f.mocap_system_id, f.load_component_id),
                (s.gcs_system_id, s.gcs_component_id),
                (AUTOPILOT.system, AUTOPILOT.component),
            ],
            seq: [0; 4],
            thrust: f.thrust.clone(),
            limits: cfg.limits,
            frame: Vec::with_capacity(crate::link::frame::MAX_FRAME_LEN),
            skipped: 0,
            error: None,
        }
    }

    fn write(&mut self, t: f64, from: Sender, msg: Result<MavMessage, impl std::fmt::Debug>) {
        let (Ok(msg), None) = (msg, &self.error) else {
            self.skipped += u64::from(self.error.is_none());
            return;
        };
        let i = from as usize;
        let header = MavHeader {
            system_id: self.ids[i].0.into(),
            component_id: self.ids[i].1,
            sequence: self.seq[i],
        };
        self.seq[i] = self.seq[i].wrapping_add(1);
        self.frame.clear();
        encode_v2_into(&header, &msg, &mut self.frame);
        if let Err(e) = self.out.write(stamp_us(EPOCH_US, t), &self.frame) {
            self.error = Some(e);
        }
    }

    /// A mocap frame delivered at `t_delivery` [s], stamped `t_stamp` [s]: the vehicle's
    /// pose (position NED [m], quaternion `[w, x, y, z]` FRD → NED) and the load's position
    /// (NED [m]; its attitude written as the identity, as the SITL's mocap sends it).
    pub fn mocap(
        &mut self,
        t_delivery: f64,
        t_stamp: f64,
        vehicle: Option<(Vector3<f64>, [f64; 4])>,
        load: Option<Vector3<f64>>,
    ) {
        let us = stamp_us(0, t_stamp);
        if let Some((r, q)) = vehicle {
            let m = messages::att_pos_mocap(us, q, r.into());
            self.write(t_delivery, Sender::MocapVehicle, m);
        }
        if let Some(r) = load {
            let m = messages::att_pos_mocap(us, [1.0, 0.0, 0.0, 0.0], r.into());
            self.write(t_delivery, Sender::MocapLoad, m);
        }
    }

    /// The plant's attitude (ZYX Euler φ, θ, ψ [rad]) and FRD body rates [rad/s] at `t` [s].
    pub fn attitude(&mut self, t: f64, euler: [f64; 3], rates: [f64; 3]) {
        let e = [wrap_pi(euler[0]), euler[1], wrap_pi(euler[2])];
        let m = messages::attitude(boot_ms(t), e, rates);
        self.write(t, Sender::Autopilot, m);
    }

    /// The setpoint computed at `t` [s]: `u` = (p, q, r [rad/s] FRD, f_T [N]), clamped to
    /// Table 1 and its thrust normalised by `fly`'s own output path.
    pub fn setpoint(&mut self, t: f64, u: &Input) {
        let m = crate::fly::output::to_setpoint(u, &self.limits, &self.thrust)
            .map(|c| c.to_message(AUTOPILOT, boot_ms(t)));
        self.write(t, Sender::Gcs, m);
    }

    /// Records left out because their values did not fit the messages.
    pub fn skipped(&self) -> u64 {
        self.skipped
    }

    /// Flush; the records written, or the first write error.
    pub fn finish(mut self) -> io::Result<u64> {
        if let Some(e) = self.error.take() {
            return Err(e);
        }
        self.out.flush()?;
        Ok(self.out.records())
    }
}

/// `base` [µs] plus `t` [s], rounded to the µs; times before 0 or not finite as 0.
fn stamp_us(base: u64, t: f64) -> u64 {
    let us = if t.is_finite() && t > 0.0 {
        (t * 1e6).round().min(1e15) as u64
    } else {
        0
    };
    base + us
}

/// `t` [s] as `time_boot_ms`, rounded to the ms (saturating at u32::MAX ms, 49 days).
fn boot_ms(t: f64) -> u32 {
    (stamp_us(0, t).saturating_add(500) / 1000).min(u32::MAX as u64) as u32
}

/// An angle [rad] into [−π, π).
fn wrap_pi(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
}
