//! The per-tick record `slung fly` writes into its tlog so that `slung replay` can re-run
//! the controller exactly: a DEBUG_FLOAT_ARRAY named [`TICK_NAME`] (recorded only, never
//! sent on the wire), `time_usec` = the tick time [µs since the start of `fly`], carrying
//! the controller state x_c (NED/FRD, SI, after the slack substitution), the z-integrator's
//! dt, the control source, the phase, and the reference segment. Every f64 is stored as a
//! pair of f32 slots holding its high and low 32 bits (raw bits: not meant to be plotted;
//! exact), so the controller sees bit-identical inputs. (An interior-point solve's
//! iteration count, hence its answer within tolerance, can change with a last-bit change
//! of its input: an approximate encoding is not enough.)
//!
//! Also the reference published at 10 Hz as POSITION_TARGET_LOCAL_NED (NED [m], [m/s], yaw
//! [rad]), for QGroundControl's tlog player and for replay's metrics; and each setpoint's
//! command latency ([`latency_message`]), recorded only.

use super::sequencer::{ControlSource, Phase, Segment};
use crate::link::MavMessage;
use crate::model::{State, NX};
use mavlink::dialects::ardupilotmega as apm;
use nalgebra::Vector3;

/// DEBUG_FLOAT_ARRAY name of the tick record.
pub const TICK_NAME: &str = "slung_tick";
/// DEBUG_FLOAT_ARRAY array_id of the tick record.
pub const TICK_ARRAY_ID: u16 = 0x5117;

/// One controller tick of `fly`, as recorded.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickRecord {
    /// Tick time [µs since the start of `fly`]; t = time_us · 1e-6 s exactly as fly used it.
    pub time_us: u64,
    /// State handed to the controller (after the slack substitution), NED/FRD, SI.
    pub xc: State,
    /// The z integrator's dt this tick [s].
    pub dt: f64,
    /// Primary or LQR; Idle for a ground-idle tick (no controller ran: `xc` is zero, the
    /// command was zero rates and `ground_idle_thrust_n`, noted by the estimator).
    pub source: ControlSource,
    /// Whether the z integrator integrated this tick.
    pub integrate: bool,
    /// Whether the cable was taken as slack.
    pub slack: bool,
    /// The phase.
    pub phase: Phase,
    /// Whether a failsafe has fired (sticky).
    pub failsafe: bool,
    /// The reference segment.
    pub segment: Segment,
    /// Controller compute time measured by fly [ms] (wall clock; informational).
    pub solve_ms: f64,
    /// Whether fly's controller fell back this tick (e.g. the solve hit its wall-clock
    /// limit): the one input of the controller that depends on the machine, not the data.
    pub fallback: bool,
    /// [`crate::estimator::Estimator::intakes`] when the tick took its estimate: replay
    /// feeds its re-run estimator exactly that many samples before this tick (0 in files
    /// written before the field existed: replay then feeds by time).
    pub intakes: u64,
}

/// All phases, in the order of their record index.
pub const PHASES: [Phase; 14] = [
    Phase::WaitState,
    Phase::Engage,
    Phase::Takeoff,
    Phase::Ramp,
    Phase::Track,
    Phase::Hover,
    Phase::Lower,
    Phase::Sidestep,
    Phase::Land,
    Phase::Handover,
    Phase::FailsafeHold,
    Phase::FailsafeLand,
    Phase::Done,
    Phase::Stop,
];

fn split(v: f64) -> (f32, f32) {
    let b = v.to_bits();
    (f32::from_bits((b >> 32) as u32), f32::from_bits(b as u32))
}

fn join(hi: f32, lo: f32) -> f64 {
    f64::from_bits((hi.to_bits() as u64) << 32 | lo.to_bits() as u64)
}

/// Store `v` bit-exact in the slots `i`, `i + 1` of a DEBUG_FLOAT_ARRAY's data.
fn put(d: &mut [f32; 58], i: usize, v: f64) {
    let (h, l) = split(v);
    d[i] = h;
    d[i + 1] = l;
}

/// A record-only DEBUG_FLOAT_ARRAY named `name` (at most 10 bytes).
fn float_array(name: &str, array_id: u16, time_usec: u64, data: [f32; 58]) -> MavMessage {
    let mut n = [0u8; 10];
    n[..name.len()].copy_from_slice(name.as_bytes());
    MavMessage::DEBUG_FLOAT_ARRAY(apm::DEBUG_FLOAT_ARRAY_DATA {
        time_usec,
        array_id,
        name: n.into(),
        data,
    })
}

/// Whether `m` is the record-only array `name` / `array_id`.
fn is_array(m: &apm::DEBUG_FLOAT_ARRAY_DATA, name: &str, array_id: u16) -> bool {
    m.array_id == array_id && m.name.to_str().is_ok_and(|n| n == name)
}

const SEG: usize = 32;

impl TickRecord {
    /// The tick time [s], bit-identical to the time fly used.
    pub fn t(&self) -> f64 {
        self.time_us as f64 * 1e-6
    }

    /// Encode as a DEBUG_FLOAT_ARRAY.
    pub fn to_message(&self) -> MavMessage {
        let mut d = [0f32; 58];
        for k in 0..NX {
            put(&mut d, 2 * k, self.xc[k]);
        }
        put(&mut d, 26, self.dt);
        let mut seg = [0f64; 9];
        let kind = match self.segment {
            Segment::Hold { p, yaw } => {
                seg[..3].copy_from_slice(p.as_slice());
                seg[3] = yaw;
                0.0
            }
            Segment::Line {
                from,
                to,
                t0,
                speed,
                yaw,
            } => {
                seg[..3].copy_from_slice(from.as_slice());
                seg[3..6].copy_from_slice(to.as_slice());
                seg[6] = t0;
                seg[7] = speed;
                seg[8] = yaw;
                1.0
            }
            Segment::Trajectory { t0 } => {
                seg[0] = t0;
                2.0
            }
            Segment::Brake {
                from,
                v0,
                t0,
                decel,
                yaw,
            } => {
                seg[..3].copy_from_slice(from.as_slice());
                seg[3..6].copy_from_slice(v0.as_slice());
                seg[6] = t0;
                seg[7] = decel;
                seg[8] = yaw;
                3.0
            }
        };
        for (k, v) in seg.iter().enumerate() {
            put(&mut d, SEG + 2 * k, *v);
        }
        put(&mut d, 50, self.solve_ms);
        put(&mut d, 53, self.intakes as f64);
        d[28] = match self.source {
            ControlSource::Lqr => 2.0,
            ControlSource::Idle => 3.0,
            _ => 1.0,
        };
        d[29] = self.integrate as u8 as f32;
        d[30] = PHASES.iter().position(|p| *p == self.phase).unwrap_or(0) as f32;
        d[31] = (self.failsafe as u8 | (self.slack as u8) << 1 | (self.fallback as u8) << 2) as f32;
        d[52] = kind;
        float_array(TICK_NAME, TICK_ARRAY_ID, self.time_us, d)
    }

    /// Decode a DEBUG_FLOAT_ARRAY written by [`TickRecord::to_message`]; `None` for any
    /// other array or an inconsistent one (untrusted file input: never panics).
    pub fn from_message(m: &apm::DEBUG_FLOAT_ARRAY_DATA) -> Option<TickRecord> {
        if !is_array(m, TICK_NAME, TICK_ARRAY_ID) {
            return None;
        }
        let d = &m.data;
        let get = |i: usize| join(d[i], d[i + 1]);
        let mut xc = State::zeros();
        for k in 0..NX {
            xc[k] = get(2 * k);
        }
        let seg: Vec<f64> = (0..9).map(|k| get(SEG + 2 * k)).collect();
        let segment = match d[52] as u8 {
            0 => Segment::Hold {
                p: Vector3::new(seg[0], seg[1], seg[2]),
                yaw: seg[3],
            },
            1 => Segment::Line {
                from: Vector3::new(seg[0], seg[1], seg[2]),
                to: Vector3::new(seg[3], seg[4], seg[5]),
                t0: seg[6],
                speed: seg[7],
                yaw: seg[8],
            },
            2 => Segment::Trajectory { t0: seg[0] },
            3 => Segment::Brake {
                from: Vector3::new(seg[0], seg[1], seg[2]),
                v0: Vector3::new(seg[3], seg[4], seg[5]),
                t0: seg[6],
                decel: seg[7],
                yaw: seg[8],
            },
            _ => return None,
        };
        let source = match d[28] as u8 {
            1 => ControlSource::Primary,
            2 => ControlSource::Lqr,
            3 => ControlSource::Idle,
            _ => return None,
        };
        let flags = d[31] as u8;
        let r = TickRecord {
            time_us: m.time_usec,
            xc,
            dt: get(26),
            source,
            integrate: d[29] != 0.0,
            slack: flags & 2 != 0,
            phase: *PHASES.get(d[30] as usize)?,
            failsafe: flags & 1 != 0,
            segment,
            solve_ms: get(50),
            fallback: flags & 4 != 0,
            intakes: {
                let n = get(53);
                if n.is_finite() && (0.0..9.0e15).contains(&n) {
                    n as u64
                } else {
                    0
                }
            },
        };
        (r.xc.iter().all(|v| v.is_finite())
            && r.dt.is_finite()
            && seg.iter().all(|v| v.is_finite()))
        .then_some(r)
    }
}

/// DEBUG_FLOAT_ARRAY name of the ahead-solve record.
pub const AHEAD_NAME: &str = "slung_ahd";
/// DEBUG_FLOAT_ARRAY array_id of the ahead-solve record.
pub const AHEAD_ARRAY_ID: u16 = 0x5119;

/// A tick's command solved ahead (`[fly] solve_ahead`, [`crate::mpc::ahead`]), as
/// recorded beside the tick's own [`TickRecord`] (same `time_usec`): the state and time
/// the ahead solve planned from, bit-exact as the tick record's fields, so that replay
/// solves the same QP and corrects it to the tick record's state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AheadRecord {
    /// The tick's time [µs since the start of `fly`], as its tick record's.
    pub time_us: u64,
    /// The time the ahead solve planned from [s of fly's clock].
    pub t_plan: f64,
    /// The state handed to the controller then (the target shift of `[fly.offset_free]`
    /// applied), NED/FRD, SI.
    pub xc: State,
    /// The ahead solve's compute time [ms] (wall clock; informational).
    pub solve_ms: f64,
    /// Whether the tick's command was corrected from it (else the tick solved afresh).
    pub used: bool,
}

impl AheadRecord {
    /// Encode as a DEBUG_FLOAT_ARRAY.
    pub fn to_message(&self) -> MavMessage {
        let mut d = [0f32; 58];
        for k in 0..NX {
            put(&mut d, 2 * k, self.xc[k]);
        }
        put(&mut d, 26, self.t_plan);
        put(&mut d, 28, self.solve_ms);
        d[30] = self.used as u8 as f32;
        float_array(AHEAD_NAME, AHEAD_ARRAY_ID, self.time_us, d)
    }

    /// Decode a DEBUG_FLOAT_ARRAY written by [`AheadRecord::to_message`]; `None` for any
    /// other array or a non-finite one (untrusted file input: never panics).
    pub fn from_message(m: &apm::DEBUG_FLOAT_ARRAY_DATA) -> Option<AheadRecord> {
        if !is_array(m, AHEAD_NAME, AHEAD_ARRAY_ID) {
            return None;
        }
        let d = &m.data;
        let get = |i: usize| join(d[i], d[i + 1]);
        let xc = State::from_fn(|k, _| get(2 * k));
        let r = AheadRecord {
            time_us: m.time_usec,
            t_plan: get(26),
            xc,
            solve_ms: get(28),
            used: d[30] != 0.0,
        };
        (r.xc.iter().all(|v| v.is_finite()) && r.t_plan.is_finite()).then_some(r)
    }
}

/// STATUSTEXT prefix of the trajectory `fly` flew ([`crate::mpc::Reference::spec`]).
pub const TRAJECTORY_PREFIX: &str = "slung trajectory: ";
/// STATUSTEXT prefix of a failsafe and its reason.
pub const FAILSAFE_PREFIX: &str = "slung failsafe: ";
/// STATUSTEXT `id` of the trajectory record.
pub const TRAJECTORY_TEXT_ID: u16 = 0x5117;
/// STATUSTEXT `id` of the failsafe record.
pub const FAILSAFE_TEXT_ID: u16 = 0x5118;

pub use crate::link::messages::{text_messages, TextAssembler};

/// The reference at `t` as POSITION_TARGET_LOCAL_NED (position, velocity by central
/// difference, yaw), `time_boot_ms` = t in ms. Non-finite values are refused (`None`).
pub fn reference_message(reference: &dyn crate::mpc::Reference, t: f64) -> Option<MavMessage> {
    let p = reference.position(t);
    let h = 1e-3;
    let v = (reference.position(t + h) - reference.position(t - h)) / (2.0 * h);
    let yaw = reference.yaw(t);
    let all = [p.x, p.y, p.z, v.x, v.y, v.z, yaw];
    if !all
        .iter()
        .all(|c| c.is_finite() && c.abs() < f32::MAX as f64)
    {
        return None;
    }
    Some(MavMessage::POSITION_TARGET_LOCAL_NED(
        apm::POSITION_TARGET_LOCAL_NED_DATA {
            time_boot_ms: (t * 1e3) as u32,
            x: p.x as f32,
            y: p.y as f32,
            z: p.z as f32,
            vx: v.x as f32,
            vy: v.y as f32,
            vz: v.z as f32,
            yaw: yaw as f32,
            // Acceleration and yaw rate are not published.
            type_mask: apm::PositionTargetTypemask::from_bits_truncate(0x01C0 | 0x0800),
            coordinate_frame: apm::MavFrame::MAV_FRAME_LOCAL_NED,
            ..Default::default()
        },
    ))
}

/// DEBUG_VECT name of the per-setpoint latency record.
pub const LATENCY_NAME: &str = "slung_lat";

/// The command latency of the setpoint of tick `t_tick` [s] as DEBUG_VECT
/// [`LATENCY_NAME`] (recorded only): `time_usec` = the tick time [µs since the start of
/// fly], x = from the newest vehicle sample's arrival to the setpoint leaving the socket
/// [s], y = from that sample's stamp (on fly's clock) [s], z = 0.
pub fn latency_message(t_tick: f64, from_arrival: f64, from_stamp: f64) -> MavMessage {
    let mut name = [0u8; 10];
    name[..LATENCY_NAME.len()].copy_from_slice(LATENCY_NAME.as_bytes());
    let f = |v: f64| if v.is_finite() { v as f32 } else { f32::NAN };
    MavMessage::DEBUG_VECT(apm::DEBUG_VECT_DATA {
        time_usec: (t_tick.max(0.0) * 1e6).round() as u64,
        x: f(from_arrival),
        y: f(from_stamp),
        z: 0.0,
        name: name.into(),
    })
}

/// The latencies (from arrival [s], from stamp [s]) of a DEBUG_VECT written by
/// [`latency_message`]; `None` for any other or a non-finite one (file input).
pub fn latency_from_message(m: &apm::DEBUG_VECT_DATA) -> Option<(f64, f64)> {
    if m.name.to_str().ok()? != LATENCY_NAME || !(m.x.is_finite() && m.y.is_finite()) {
        return None;
    }
    Some((m.x as f64, m.y as f64))
}
