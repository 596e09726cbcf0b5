//! The streams `slung identify` fits, pulled out of a tlog and put on one clock: the
//! vehicle's and the load's mocap poses (ATT_POS_MOCAP from the configured mocap ids), the
//! setpoints sent (SET_ATTITUDE_TARGET from the configured GCS id: FRD body rates and
//! normalised thrust) and the autopilot's measured body rates (ATTITUDE).
//!
//! **The clock** is the mocap's (`time_usec`), in seconds from the first vehicle pose. The
//! tlog's own record stamps are not used: a lockstep or sped-up flight is not written in
//! real time. A stream with its own stamps (the setpoints' `time_boot_ms`, ATTITUDE's) is
//! put on the mocap clock by the smallest offset that leaves (almost: the 98th percentile,
//! against a damaged record) every record no earlier than the newest mocap stamp received
//! before it in the file: a setpoint is sent after the pose it answers, a measurement
//! arrives after the poses stamped before it. A stream whose stamps do not rise is placed
//! at the newest mocap stamp instead (file order). Hence the identified latency is the
//! dead time from the newest pose fly held when it sent a setpoint to the vehicle's
//! response; mocap transport latency is part of it only where the autopilot's clock and
//! the mocap's agree on it.
//!
//! Untrusted input: every value is checked finite (the link's decoders), poses whose
//! stamp stands off its neighbours' trend (replay's rule) or does not rise are dropped,
//! and every loop is bounded by the number of records.

use crate::config::Config;
use crate::link::messages::{self, Inbound};
use crate::link::tlog::TlogRecord;
use crate::link::MavMessage;
use crate::model::attitude::unit_quaternion;
use nalgebra::{UnitQuaternion, Vector3};

/// A mocap pose on the identify clock.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// Time [s] (mocap clock, from the first vehicle pose).
    pub t: f64,
    /// Position NED [m].
    pub r: Vector3<f64>,
    /// Attitude, FRD body → NED.
    pub q: UnitQuaternion<f64>,
}

/// A setpoint sent, on the identify clock.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Setpoint {
    /// Time [s].
    pub t: f64,
    /// Commanded body rates p, q, r, FRD [rad/s].
    pub rates: [f64; 3],
    /// Commanded normalised thrust u ∈ [0, 1] [-].
    pub thrust: f64,
}

/// A measured body rate (ATTITUDE), on the identify clock.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rates {
    /// Time [s].
    pub t: f64,
    /// p, q, r, FRD [rad/s].
    pub pqr: [f64; 3],
}

/// The streams of one flight.
#[derive(Debug, Clone, Default)]
pub struct Series {
    /// Vehicle poses, stamps rising.
    pub vehicle: Vec<Pose>,
    /// Load poses, stamps rising.
    pub load: Vec<Pose>,
    /// Setpoints sent, in time order.
    pub setpoints: Vec<Setpoint>,
    /// Measured body rates, in time order.
    pub rates: Vec<Rates>,
    /// The spans [s, s] in which the autopilot obeyed the setpoints (PX4 OFFBOARD,
    /// ArduPilot GUIDED_NOGPS, armed), by its HEARTBEATs: from the first one that shows it
    /// to the last (the mode changed up to a heartbeat period outside). None: the tlog has
    /// no autopilot heartbeat, and every span counts.
    pub obeyed: Option<Vec<(f64, f64)>>,
    /// How each stream was put on the clock, for the report.
    pub notes: Vec<String>,
}

/// Which body a mocap pose from `sysid`/`compid` is, by `[fly]`'s ids: 0 the vehicle, 1
/// the load, `None` neither.
fn mocap_body(fly: &crate::fly::config::FlyConfig, sysid: u8, compid: u8) -> Option<usize> {
    if sysid != fly.mocap_system_id {
        None
    } else if compid == fly.vehicle_component_id {
        Some(0)
    } else if compid == fly.load_component_id {
        Some(1)
    } else {
        None
    }
}

/// The mocap records (by index) whose `time_usec` stands off its body's trend.
fn off_trend_mocap(records: &[TlogRecord], cfg: &Config) -> Vec<bool> {
    let fly = &cfg.fly;
    let mut bodies: [(Vec<usize>, Vec<u64>); 2] = Default::default();
    for (i, rec) in records.iter().enumerate() {
        if let MavMessage::ATT_POS_MOCAP(d) = &rec.msg {
            let h = &rec.header;
            let Some(b) = mocap_body(fly, h.system_id as u8, h.component_id) else {
                continue;
            };
            bodies[b].0.push(i);
            bodies[b].1.push(d.time_usec);
        }
    }
    let mut out = vec![false; records.len()];
    for (idx, us) in &bodies {
        for (i, off) in idx.iter().zip(crate::link::tlog::stamps::off_trend(us)) {
            out[*i] = off;
        }
    }
    out
}

/// A record's own stamp [s] and the newest mocap stamp before it in the file [s].
struct Stamped<T> {
    own: Option<f64>,
    newest: f64,
    value: T,
}

/// Put `items` on the mocap clock (see the module doc); `what` names the stream.
fn place<T>(items: Vec<Stamped<T>>, what: &str, notes: &mut Vec<String>) -> Vec<(f64, T)> {
    let own: Vec<f64> = items.iter().filter_map(|s| s.own).collect();
    let rising = own.len() == items.len()
        && own.len() >= 2
        && own.windows(2).all(|w| w[1] >= w[0])
        && own[own.len() - 1] > own[0];
    if !rising {
        notes.push(format!(
            "{what}: at the newest mocap stamp received before each (its own stamps do not rise)"
        ));
        return items.into_iter().map(|s| (s.newest, s.value)).collect();
    }
    let mut d: Vec<f64> = items
        .iter()
        .map(|s| s.newest - s.own.unwrap_or(0.0))
        .collect();
    d.sort_by(f64::total_cmp);
    let c = d[((d.len() - 1) as f64 * 0.98).round() as usize];
    notes.push(format!(
        "{what}: own stamps + {c:.4} s (the smallest offset after the newest mocap pose received)"
    ));
    items
        .into_iter()
        .map(|s| (s.own.unwrap_or(0.0) + c, s.value))
        .collect()
}

impl Series {
    /// Pull the streams out of `records` (file order), with the ids of `cfg`'s `[fly]` and
    /// `[fly.session]`.
    pub fn from_records(records: &[TlogRecord], cfg: &Config) -> Series {
        let fly = &cfg.fly;
        let gcs = fly.session.gcs_system_id;
        let mut vehicle: Vec<(u64, Pose)> = Vec::new();
        let mut load: Vec<(u64, Pose)> = Vec::new();
        let mut setpoints = Vec::new();
        let mut rates = Vec::new();
        // The autopilot: the sender of the first ATTITUDE that is neither us nor the mocap.
        let mut autopilot: Option<u8> = None;
        let mut newest: Option<u64> = None;
        // (newest mocap stamp at arrival [µs], obeying) per autopilot heartbeat.
        let mut beats: Vec<(u64, bool)> = Vec::new();
        // A damaged stamp (a flipped byte the CRC let through) far off its neighbours'
        // trend is dropped before anything uses it: one such stamp would otherwise end the
        // rising stream, or date the setpoints after it. Per body, replay's rule.
        let off = off_trend_mocap(records, cfg);
        let mut dropped = 0usize;
        for (i, rec) in records.iter().enumerate() {
            match &rec.msg {
                MavMessage::ATT_POS_MOCAP(_) => {
                    let Ok(Some(Inbound::Mocap(m))) = messages::decode(&rec.header, &rec.msg)
                    else {
                        continue;
                    };
                    let Some(b) = mocap_body(fly, m.sysid, m.compid) else {
                        continue;
                    };
                    if off[i] {
                        dropped += 1;
                        continue;
                    }
                    let list = if b == 0 { &mut vehicle } else { &mut load };
                    if list.last().is_some_and(|(us, _)| m.time_usec <= *us) {
                        continue;
                    }
                    let q = unit_quaternion(&m.q);
                    list.push((
                        m.time_usec,
                        Pose {
                            t: 0.0,
                            r: Vector3::from(m.position_ned),
                            q,
                        },
                    ));
                    newest = Some(newest.map_or(m.time_usec, |n| n.max(m.time_usec)));
                }
                MavMessage::SET_ATTITUDE_TARGET(d) if rec.header.system_id as u8 == gcs => {
                    let (Some(n), Ok(a)) =
                        (newest, messages::decode_attitude_target(&rec.header, d))
                    else {
                        continue;
                    };
                    setpoints.push(Stamped {
                        own: Some(a.time_boot_ms as f64 * 1e-3),
                        newest: n as f64 * 1e-6,
                        value: (a.rates, a.thrust),
                    });
                }
                MavMessage::HEARTBEAT(_) => {
                    let (Some(n), Ok(Some(Inbound::Heartbeat(h)))) =
                        (newest, messages::decode(&rec.header, &rec.msg))
                    else {
                        continue;
                    };
                    if !h.is_autopilot()
                        || h.sysid == gcs
                        || autopilot.is_some_and(|a| a != h.sysid)
                    {
                        continue;
                    }
                    autopilot = Some(h.sysid);
                    let obeys = h.armed && (h.is_px4_offboard() || h.is_ardupilot_guided_nogps());
                    beats.push((n, obeys));
                }
                MavMessage::ATTITUDE(_) => {
                    let s = rec.header.system_id as u8;
                    if s == gcs || s == fly.mocap_system_id || autopilot.is_some_and(|a| a != s) {
                        continue;
                    }
                    let (Some(n), Ok(Some(Inbound::Attitude(a)))) =
                        (newest, messages::decode(&rec.header, &rec.msg))
                    else {
                        continue;
                    };
                    autopilot = Some(s);
                    rates.push(Stamped {
                        own: Some(a.time_boot_ms as f64 * 1e-3),
                        newest: n as f64 * 1e-6,
                        value: a.body_rates,
                    });
                }
                _ => {}
            }
        }
        let mut out = Series::default();
        if dropped > 0 {
            out.notes.push(format!(
                "{dropped} mocap poses dropped: their stamps stand off their neighbours' trend"
            ));
        }
        let Some(&(us0, _)) = vehicle.first() else {
            return out;
        };
        let t0 = us0 as f64 * 1e-6;
        if beats.is_empty() {
            out.notes.push(
                "no autopilot HEARTBEAT: every span with setpoints is taken as obeyed".into(),
            );
        } else {
            let mut spans = Vec::new();
            let mut open: Option<(f64, f64)> = None;
            for &(us, obeys) in &beats {
                let t = us as f64 * 1e-6 - t0;
                open = match (open, obeys) {
                    (None, true) => Some((t, t)),
                    (Some((a, _)), true) => Some((a, t)),
                    (Some(span), false) => {
                        spans.push(span);
                        None
                    }
                    (None, false) => None,
                };
            }
            spans.extend(open);
            out.obeyed = Some(spans);
        }
        let on_clock = |list: Vec<(u64, Pose)>| -> Vec<Pose> {
            list.into_iter()
                .map(|(us, p)| Pose {
                    t: us as f64 * 1e-6 - t0,
                    ..p
                })
                .collect()
        };
        out.vehicle = on_clock(vehicle);
        out.load = on_clock(load);
        let mut sp = place(setpoints, "setpoints", &mut out.notes);
        sp.sort_by(|a, b| a.0.total_cmp(&b.0));
        out.setpoints = sp
            .into_iter()
            .map(|(t, (rates, thrust))| Setpoint {
                t: t - t0,
                rates,
                thrust,
            })
            .collect();
        let mut ra = place(rates, "ATTITUDE body rates", &mut out.notes);
        ra.sort_by(|a, b| a.0.total_cmp(&b.0));
        out.rates = ra
            .into_iter()
            .map(|(t, pqr)| Rates { t: t - t0, pqr })
            .collect();
        out
    }

    /// Whether the autopilot obeyed the setpoints at `t` (see [`Series::obeyed`]).
    pub fn obeys_at(&self, t: f64) -> bool {
        match &self.obeyed {
            None => true,
            Some(spans) => spans.iter().any(|(a, b)| t >= *a && t <= *b),
        }
    }

    /// The setpoint in force at time `t` (the last one sent at or before it).
    pub fn setpoint_at(&self, t: f64) -> Option<&Setpoint> {
        let k = self.setpoints.partition_point(|s| s.t <= t);
        k.checked_sub(1).map(|k| &self.setpoints[k])
    }
}
