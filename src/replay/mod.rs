//! `slung replay`: re-runs a recorded flight offline. Owns the rebuilding of the streams of
//! a tlog (mocap, attitude, commands, `fly`'s tick records) in timestamp order, the
//! open-loop re-run of the estimator and a controller at the recorded tick times, and the
//! report: tracking metrics (the keys of `slung sim --json`), recomputed against recorded
//! commands, phases and failsafe events, link statistics. Pure: the recorded times are the
//! only clock, so the same file and configuration give the same report, byte for byte.
//!
//! Time: seconds since the start of `fly` ([`crate::fly::record`]) when the file carries
//! tick records, else since the first record. Frames: NED inertial, FRD body.

pub mod csv;
pub mod link_stats;
mod parallel;

use crate::config::Config;
use crate::estimator::Estimator;
use crate::fly::intake::Router;
use crate::fly::output::as_received;
use crate::fly::record::{self, AheadRecord, TickRecord};
use crate::fly::sequencer::{controller_state, ControlSource, PhaseReference, Segment};
use crate::fly::to_setpoint;
use crate::link::messages::{self, Inbound};
use crate::link::tlog::stamps;
use crate::link::tlog::{TlogCounts, TlogRecord};
use crate::link::MavMessage;
use crate::metrics::{self, Metrics, RunInfo, Tick};
use crate::model::{self, idx, Input};
use crate::mpc::ZIntegrator;
use crate::mpc::{Controller, Fallback, OffsetFree, Reference};
use nalgebra::Vector3;
use serde::Serialize;

pub use link_stats::LinkReport;
pub use stamps::StampRejects;

/// How the reference was obtained.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Alignment {
    /// The trajectory starts at this time [s] on the replay clock (`--t0`).
    Given(f64),
    /// Find the start that best fits the vehicle's estimated positions.
    BestFit,
}

/// What a replay runs.
pub struct ReplayOptions {
    /// Model, limits, controller settings, `[fly]` (ids, thrust model, z integrator) and
    /// `[estimator]`.
    pub config: Config,
    /// The controller re-run on the data (Primary ticks).
    pub controller: Box<dyn Controller>,
    /// The LQR re-run on the ticks where `fly` used its solver failsafe.
    pub lqr: Box<dyn Controller>,
    /// The reference: `None` takes the trajectory `fly` recorded in the file (its spec, and
    /// the tick records give its start), else the config's figure-eight; `Some` overrides
    /// it (and, for files without tick records, is the reference to align).
    pub trajectory: Option<Box<dyn Reference>>,
    /// Alignment of `trajectory` when the file has no tick records.
    pub alignment: Alignment,
    /// Feed the controller the re-run estimator's state even when tick records carry the
    /// state `fly` used (to try estimator changes on real data).
    pub reestimate: bool,
    /// Solve on several threads (None: on this one). Used when the controller's inputs
    /// are all known up front: tick records, without `reestimate`.
    pub parallel: Option<Parallel>,
}

/// Builds one (controller, LQR) pair, configured as [`ReplayOptions::controller`] and
/// [`ReplayOptions::lqr`], for a worker thread.
pub type ControllerFactory = dyn Fn() -> (Box<dyn Controller>, Box<dyn Controller>) + Sync;

/// The most threads a replay solves on [-] (more are not started, whatever is asked).
pub const MAX_JOBS: usize = 256;

/// Solving the recorded ticks on several threads. The result is the same, bit for bit,
/// as a sequential replay's (see `solve_chunks`); only the wall-clock time changes.
pub struct Parallel {
    /// Worker threads (1: one worker, no speed-up; at most [`MAX_JOBS`]).
    pub jobs: usize,
    /// Builds each worker's controllers.
    pub build: Box<ControllerFactory>,
}

/// Recomputed against recorded commands, per axis.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct CommandDiff {
    /// Ticks with both a recomputed and a recorded command.
    pub compared: usize,
    /// Recomputed ticks without a recorded SET_ATTITUDE_TARGET (not sent, or lost).
    pub unmatched: usize,
    /// max |Δ| of p, q, r [rad/s] and of the normalised thrust.
    pub max_abs: [f64; 4],
    /// mean |Δ|, same order.
    pub mean_abs: [f64; 4],
    /// Ticks where fly's controller fell back (its solve hit the wall-clock limit, or
    /// failed); replay solves those without a time limit, so they, and the warm-started
    /// solves after them, differ by design.
    pub fly_fallback_ticks: usize,
    /// Replay time of fly's first fallback [s] (None: there was none).
    pub first_fly_fallback_t: Option<f64>,
    /// Ticks compared before fly's first fallback.
    pub compared_before_fallback: usize,
    /// max |Δ| per axis over those ticks (the controller is deterministic there).
    pub max_abs_before_fallback: [f64; 4],
}

/// One event of the flight (phase change, mode change, failsafe, autopilot message).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Event {
    /// Replay clock [s].
    pub t: f64,
    /// What happened.
    pub what: String,
}

/// The estimator re-run against the state `fly` used (tick records only). With another
/// `[estimator] load_source` than the flight's (`slung replay --config`), e.g. a
/// tracked-load flight re-run with `"observer"`, these are the re-run estimator's errors
/// against the flight's tracked state.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct EstimatorCheck {
    /// The re-run estimator's `load_source` ("mocap" or "observer").
    pub load_source: crate::estimator::LoadSource,
    /// Ticks compared.
    pub ticks: usize,
    /// max over ticks of |Δ position| of the vehicle [m].
    pub max_vehicle_position_m: f64,
    /// RMS over ticks of |Δ position| of the vehicle [m].
    pub rms_vehicle_position_m: f64,
    /// max over ticks of |Δ (x_L, y_L)| of the load, NED [m] (ticks with a taut cable).
    pub max_load_position_m: f64,
    /// RMS over the same ticks of |Δ (x_L, y_L)| of the load, NED [m].
    pub rms_load_position_m: f64,
    /// Ticks with a taut cable (those of the load figures).
    pub taut_ticks: usize,
    /// max over ticks and the 13 components of |Δ x_c| (SI units of each component).
    pub max_state_abs: f64,
    /// The re-run estimator's counters up to the last tick replayed: per body, the samples
    /// accepted, rejected by reason, and the track's (re)initialisations (what to look at
    /// when tuning `[estimator]`'s gates on a recorded flight).
    pub stats: crate::estimator::Stats,
}

/// The result of a replay.
pub struct ReplayResult {
    /// Tracking metrics (keys of `slung sim --json`) on the tracked part of the flight.
    pub metrics: Metrics,
    /// Where the reference came from, in words.
    pub reference: String,
    /// Where the controller's state came from, in words.
    pub state_source: String,
    /// Recomputed vs recorded SET_ATTITUDE_TARGET.
    pub commands: CommandDiff,
    /// Phase changes (from the tick records).
    pub phases: Vec<Event>,
    /// Autopilot mode and arming changes (heartbeats).
    pub modes: Vec<Event>,
    /// Failsafes and autopilot warnings (STATUSTEXT severity ≤ WARNING).
    pub failsafes: Vec<Event>,
    /// Estimator re-run vs recorded state.
    pub estimator: EstimatorCheck,
    /// Link statistics.
    pub link: LinkReport,
    /// Every replayed tick (replay clock), for CSV and figures.
    pub ticks: Vec<Tick>,
    /// Ticks of the tracking phase, trajectory time, as used for `metrics`.
    pub track: Vec<Tick>,
    /// The reader's counts.
    pub counts: TlogCounts,
    /// Records left out for an implausible timestamp, by reason ([`stamps`]).
    pub rejected_stamps: StampRejects,
    /// fly's tick records left out because their tick time stood far off the trend of the
    /// others (see [`stamps`]; the frame's CRC survived damage to the payload).
    pub rejected_tick_records: u64,
    /// Records with tick records (`fly` files).
    pub tick_records: usize,
    /// Ticks fly solved ahead (`[fly] solve_ahead`, their `slung_ahd` records), and of
    /// those the ones whose command it corrected from the ahead solve (else it solved the
    /// tick afresh); (0, 0) in files without them.
    pub ahead_ticks: (usize, usize),
    /// The command latency fly recorded per setpoint (`None` in files without it).
    pub latency: Option<crate::metrics::Latency>,
    /// fly's disturbance observer re-run (`None` with `[fly.offset_free]` off).
    pub offset_free: Option<OffsetFreeReport>,
}

/// The disturbance observer of `[fly.offset_free]`, re-run on the flight.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct OffsetFreeReport {
    /// The estimate at the last tick (d_F NED, d_L north/east) [m/s²].
    pub last: crate::mpc::offset_free::Disturbance,
    /// The largest |component| of each over the flight [m/s²].
    pub max_abs: crate::mpc::offset_free::Disturbance,
    /// Residuals formed (estimate updates) [-].
    pub updates: u64,
    /// Targets refused (not converged or outside Table 1; the previous one kept) [-].
    pub target_failures: u64,
}

impl OffsetFreeReport {
    fn take(&mut self, of: &OffsetFree) {
        let d = of.estimate();
        self.last = d;
        for (m, v) in self.max_abs.vehicle.iter_mut().zip(d.vehicle) {
            *m = m.max(v.abs());
        }
        for (m, v) in self.max_abs.load.iter_mut().zip(d.load) {
            *m = m.max(v.abs());
        }
        self.updates = of.updates;
        self.target_failures = of.target_failures;
    }
}

impl ReplayResult {
    /// The JSON report: the `slung sim` keys plus replay's sections. Deterministic (no
    /// wall-clock values: solve times are the ones `fly` recorded).
    pub fn to_json(&self) -> serde_json::Value {
        let mut v = serde_json::to_value(&self.metrics).expect("metrics serialise");
        v["reference"] = self.reference.clone().into();
        v["state_source"] = self.state_source.clone().into();
        v["ticks"] = self.ticks.len().into();
        v["tick_records"] = self.tick_records.into();
        v["ahead_ticks"] = serde_json::json!({
            "recorded": self.ahead_ticks.0,
            "corrected": self.ahead_ticks.1,
        });
        v["commands"] = serde_json::to_value(&self.commands).expect("serialise");
        v["phases"] = serde_json::to_value(&self.phases).expect("serialise");
        v["modes"] = serde_json::to_value(&self.modes).expect("serialise");
        v["failsafes"] = serde_json::to_value(&self.failsafes).expect("serialise");
        v["estimator"] = serde_json::to_value(&self.estimator).expect("serialise");
        v["link"] = serde_json::to_value(&self.link).expect("serialise");
        v["tlog"] = counts_json(&self.counts);
        v["tlog"]["rejected_stamps"] =
            serde_json::to_value(self.rejected_stamps).expect("serialise");
        v["tlog"]["rejected_tick_records"] = self.rejected_tick_records.into();
        v["latency"] = serde_json::to_value(self.latency).expect("serialise");
        v["offset_free"] = serde_json::to_value(self.offset_free).expect("serialise");
        v
    }
}

/// The reader's counts as JSON.
pub fn counts_json(c: &TlogCounts) -> serde_json::Value {
    serde_json::json!({
        "records": c.records,
        "per_message": c.per_message,
        "little_endian": c.little_endian,
        "implausible_timestamps": c.implausible_timestamps,
        "bad_crc": c.bad_crc,
        "unknown_msg": c.unknown_msg,
        "parse_errors": c.parse_errors,
        "garbage_bytes": c.garbage_bytes,
        "resyncs": c.resyncs,
        "truncated_tail": c.truncated_tail,
    })
}

/// The estimator fed from the records, as `fly`'s I/O loop feeds it: the same allow-lists,
/// routing and clocks ([`Router`]).
struct Feed<'a> {
    cfg: &'a Config,
    est: Estimator,
    router: Router,
    /// The autopilot's system id, from its first heartbeat (as fly's session finds it).
    target: Option<u8>,
}

impl Feed<'_> {
    fn push(&mut self, t: f64, r: &TlogRecord) {
        let fly = &self.cfg.fly;
        if r.header.system_id as u8 == fly.session.gcs_system_id {
            return;
        }
        let Ok(Some(inbound)) = messages::decode(&r.header, &r.msg) else {
            return;
        };
        match self
            .router
            .take(t, r.header.system_id as u8, &inbound, self.target)
        {
            Ok(Some(taken)) => taken.apply(&mut self.est),
            Ok(None) => {}
            Err(_) => return,
        }
        if let Inbound::Heartbeat(h) = &inbound {
            if self.target.is_none()
                && !matches!(h.autopilot, messages::AutopilotKind::NotAnAutopilot)
            {
                self.target = Some(h.sysid);
            }
        }
    }
}

/// In a file without commands, ticks are replayed at most this long after a record [s].
const COVER_S: f64 = 1.0;

/// A recomputed command within this of the recorded one, per axis (rates [rad/s],
/// normalised thrust), is the command fly sent: the wire's f32 rounds to ~1e-7.
const SAME_COMMAND: f64 = 1e-5;

/// A recorded SET_ATTITUDE_TARGET: rates [rad/s] and normalised thrust.
#[derive(Debug, Clone, Copy)]
struct Recorded {
    t: f64,
    rates: [f64; 3],
    thrust: f64,
}

/// The tick the controller runs at.
struct TickIn {
    t: f64,
    rec: Option<TickRecord>,
    /// The tick's ahead solve (`[fly] solve_ahead`), if fly recorded one.
    ahead: Option<AheadRecord>,
    /// The command sent at this tick, if recorded.
    sent: Option<Recorded>,
}

/// Replay `records` (any order; sorted here by timestamp, file order breaking ties).
///
/// The records' timestamps are screened first ([`stamps`]): those refused are left out and
/// counted. Every loop below is bounded by the number of records, whatever their stamps.
pub fn replay(records: &[TlogRecord], counts: TlogCounts, mut opts: ReplayOptions) -> ReplayResult {
    let cfg = opts.config.clone();
    let verdict = stamps::judge(&records.iter().map(|r| r.timestamp_us).collect::<Vec<_>>());
    let screened: Vec<TlogRecord>;
    let mut rejected_stamps = StampRejects::default();
    let records = if verdict.iter().all(Option::is_none) {
        records
    } else {
        let mut kept = Vec::with_capacity(records.len());
        for (r, v) in records.iter().zip(&verdict) {
            match v {
                None => kept.push(r.clone()),
                Some(why) => rejected_stamps.count(*why),
            }
        }
        screened = kept;
        &screened[..]
    };
    let mut order: Vec<usize> = (0..records.len()).collect();
    order.sort_by_key(|&i| records[i].timestamp_us);
    let gcs = cfg.fly.session.gcs_system_id;

    // fly's own texts (recorded only): the trajectory it flew, and its failsafes.
    let texts = fly_texts(records, gcs);
    let recorded_spec = texts.iter().find_map(|(_, id, s)| {
        (*id == record::TRAJECTORY_TEXT_ID)
            .then(|| s.strip_prefix(record::TRAJECTORY_PREFIX))
            .flatten()
    });
    let (trajectory, trajectory_note): (Box<dyn Reference>, String) =
        match (opts.trajectory.take(), recorded_spec) {
            (Some(t), Some(spec)) => {
                let note = format!(
                    "--trajectory {} (the tlog records `{}`)",
                    t.name(),
                    short(spec)
                );
                (t, note)
            }
            (Some(t), None) => {
                let note = format!("--trajectory {}", t.name());
                (t, note)
            }
            (None, Some(spec)) => match crate::mpc::reference::from_spec(spec) {
                Ok(t) => {
                    let note = format!("the tlog's recorded trajectory {}", t.name());
                    (t, note)
                }
                Err(e) => {
                    let note = format!(
                        "the config's figure8 ({e}; pass --trajectory to choose the reference)"
                    );
                    (Box::new(cfg.figure8), note)
                }
            },
            (None, None) => (
                Box::new(cfg.figure8),
                "the config's figure8 (the tlog records no trajectory; --trajectory chooses)"
                    .to_string(),
            ),
        };

    // Tick records and their SET_ATTITUDE_TARGET, paired in file order (fly's I/O loop
    // writes each tick record before that tick's setpoint; two ticks can share a
    // millisecond after an overrun, so time_boot_ms alone does not pair them).
    // A tick record whose tick time stands far off the others' is left out (its payload
    // was damaged and the CRC survived): one such time would shift the clock origin.
    let tick_of = |r: &TlogRecord| match &r.msg {
        MavMessage::DEBUG_FLOAT_ARRAY(d) => TickRecord::from_message(d),
        _ => None,
    };
    let tick_times: Vec<u64> = records
        .iter()
        .filter_map(|r| tick_of(r).map(|tr| tr.time_us))
        .collect();
    let tick_off = stamps::off_trend(&tick_times);
    let rejected_tick_records = tick_off.iter().filter(|off| **off).count() as u64;
    let mut tick_off = tick_off.into_iter();
    let mut ticks_in: Vec<(TickRecord, Option<Recorded>, Option<AheadRecord>)> = Vec::new();
    let mut sent: Vec<(u32, Recorded)> = Vec::new();
    let mut base: Option<i128> = None;
    for r in records {
        match &r.msg {
            MavMessage::DEBUG_FLOAT_ARRAY(d) => {
                if let Some(tr) = tick_of(r).filter(|_| tick_off.next() == Some(false)) {
                    // The record is written after its tick: the smallest difference is
                    // the clock origin.
                    let b = r.timestamp_us as i128 - tr.time_us as i128;
                    base = Some(base.map_or(b, |x: i128| x.min(b)));
                    ticks_in.push((tr, None, None));
                } else if let Some(a) = AheadRecord::from_message(d) {
                    // An ahead solve's record follows its tick's.
                    if let Some(last) = ticks_in.last_mut() {
                        if last.0.time_us == a.time_us && last.2.is_none() {
                            last.2 = Some(a);
                        }
                    }
                }
            }
            MavMessage::SET_ATTITUDE_TARGET(d) if r.header.system_id as u8 == gcs => {
                if let Ok(a) = messages::decode_attitude_target(&r.header, d) {
                    let rec = Recorded {
                        t: r.timestamp_us as f64,
                        rates: a.rates,
                        thrust: a.thrust,
                    };
                    sent.push((a.time_boot_ms, rec));
                    if let Some(last) = ticks_in.last_mut() {
                        if last.1.is_none() && (last.0.t() * 1e3) as u32 == a.time_boot_ms {
                            last.1 = Some(rec);
                        }
                    }
                }
            }
            _ => {}
        }
    }
    let has_ticks = !ticks_in.is_empty();
    let base = base.unwrap_or_else(|| {
        order
            .first()
            .map(|&i| records[i].timestamp_us as i128)
            .unwrap_or(0)
    });
    let rel = |r: &TlogRecord| (r.timestamp_us as i128 - base) as f64 * 1e-6;
    for (_, s) in sent.iter_mut() {
        s.t = (s.t as i128 - base) as f64 * 1e-6;
    }

    // The tick times.
    let tick_s = cfg.controller.tick_s();
    let mut ticks: Vec<TickIn> = if has_ticks {
        ticks_in
            .iter()
            .map(|(tr, sp, ahead)| TickIn {
                t: tr.t(),
                rec: Some(*tr),
                ahead: *ahead,
                sent: *sp,
            })
            .collect()
    } else if !sent.is_empty() {
        sent.iter()
            .map(|(_, r)| TickIn {
                t: r.t,
                rec: None,
                ahead: None,
                sent: Some(*r),
            })
            .collect()
    } else {
        // No commands at all: tick over the time the file covers, at most COVER_S after
        // each record (so a gap in the file, of any length, costs no ticks).
        let times: Vec<f64> = order.iter().map(|&i| rel(&records[i])).collect();
        let mut out = Vec::new();
        let mut k = 0u64;
        for (j, &ta) in times.iter().enumerate() {
            let Some(&tb) = times.get(j + 1) else { break };
            let upto = tb.min(ta + COVER_S) / tick_s;
            k = k.max((ta / tick_s).ceil().max(0.0) as u64);
            while (k as f64) < upto {
                out.push(TickIn {
                    t: k as f64 * tick_s,
                    rec: None,
                    ahead: None,
                    sent: None,
                });
                k += 1;
            }
        }
        out
    };
    ticks.sort_by(|a, b| a.t.total_cmp(&b.t));

    let new_feed = || Feed {
        cfg: &cfg,
        est: Estimator::new(cfg.estimator.clone(), cfg.model).unwrap_or_else(|_| {
            Estimator::new(Default::default(), cfg.model).expect("default estimator")
        }),
        router: Router::new(&cfg.fly, cfg.estimator.load_source),
        target: None,
    };

    // Reference.
    let (reference_t0, reference_desc) = if has_ticks {
        (
            0.0,
            format!("tlog: fly's tick records (phase segments) with {trajectory_note}"),
        )
    } else {
        match opts.alignment {
            Alignment::Given(t0) => (
                t0,
                format!("{trajectory_note}, its start aligned by --t0 = {t0:.3} s"),
            ),
            Alignment::BestFit => {
                // A first pass of the estimator (without commands) for the positions.
                let mut f = new_feed();
                let mut next = 0usize;
                let mut pts = Vec::with_capacity(ticks.len());
                for tk in &ticks {
                    while next < order.len() && rel(&records[order[next]]) <= tk.t {
                        f.push(rel(&records[order[next]]), &records[order[next]]);
                        next += 1;
                    }
                    if let Some(e) = f.est.estimate(tk.t, f.est.apply_time(tk.t)) {
                        pts.push((tk.t, Vector3::new(e.x[idx::X], e.x[idx::Y], 0.0)));
                    }
                }
                let t0 = best_fit(&pts, trajectory.as_ref());
                (
                    t0,
                    format!("{trajectory_note}, its start aligned by best fit: t0 = {t0:.3} s"),
                )
            }
        }
    };
    let state_source = if has_ticks && !opts.reestimate {
        "tlog: the state fly fed its controller (tick records)".to_string()
    } else {
        "the estimator re-run on the recorded mocap stream".to_string()
    };

    // Re-run the controller, the z integrator and the output path.
    let p = cfg.model;
    let limits = cfg.limits;
    let fly = &cfg.fly;
    let mut zi = ZIntegrator::new();
    let mut out_ticks: Vec<Tick> = Vec::new();
    let mut track: Vec<Tick> = Vec::new();
    let mut diff = CommandDiff::default();
    let mut sums = [0.0f64; 4];
    let mut phases: Vec<Event> = Vec::new();
    let mut failsafes: Vec<Event> = Vec::new();
    let mut check = EstimatorCheck {
        load_source: cfg.estimator.load_source,
        ..Default::default()
    };
    let mut sq = [0.0f64; 2];
    let mut last_t: Option<f64> = None;
    let mut track_t0: Option<f64> = None;
    // The estimator is fed every record up to each tick, and the recomputed commands, as
    // fly's I/O loop and control thread feed it.
    // Files from this version of fly carry, with every tick, how many samples its
    // estimator had been offered: those are fed in file order (the I/O loop's order, each
    // at its recorded arrival time), so the re-run estimator sees exactly what fly's did.
    // Other files are fed by time.
    let by_intakes = has_ticks && ticks.iter().any(|k| k.rec.is_some_and(|r| r.intakes > 0));
    let u0 = model::hover_input(&p);
    let solved = match &opts.parallel {
        Some(par) if has_ticks && !opts.reestimate => {
            let shifts = if fly.offset_free.enabled {
                parallel::offset_free_shifts(&ticks, &cfg)
            } else {
                Vec::new()
            };
            Some(parallel::solve_chunks(
                &ticks,
                trajectory.as_ref(),
                par,
                cfg.controller.fallback_plan_s + 0.1,
                cfg.estimator.command_delay,
                (&shifts, &limits, u0),
            ))
        }
        _ => None,
    };
    // fly's disturbance observer, re-run (see `parallel::offset_free_shifts`).
    let mut offset_free = OffsetFree::new(fly.offset_free, p, limits);
    let mut of_report = OffsetFreeReport::default();
    let note_sent = |of: &mut OffsetFree, sent: Option<Recorded>| {
        if let Some(c) = sent {
            of.note_command(&as_received(c.rates, c.thrust, &fly.thrust));
        }
    };
    let mut feed = new_feed();
    let mut next = 0usize;
    for (i, tk) in ticks.iter().enumerate() {
        let t = tk.t;
        if by_intakes {
            let want = tk.rec.map(|r| r.intakes).unwrap_or(0);
            while next < records.len() && feed.est.intakes() < want {
                feed.push(rel(&records[next]), &records[next]);
                next += 1;
            }
        } else {
            while next < order.len() && rel(&records[order[next]]) <= t {
                feed.push(rel(&records[order[next]]), &records[order[next]]);
                next += 1;
            }
        }
        let est = &feed
            .est
            .estimate(t, feed.est.apply_time(t))
            .map(|e| (e.x, e.load_position));
        let segment = match &tk.rec {
            Some(r) => r.segment,
            None => Segment::Trajectory { t0: reference_t0 },
        };
        let reference = PhaseReference {
            segment,
            trajectory: trajectory.as_ref(),
        };
        if let Some(r) = &tk.rec {
            let name = r.phase.as_str();
            if phases.last().map(|e| e.what.as_str()) != Some(name) {
                phases.push(Event {
                    t,
                    what: name.to_string(),
                });
            }
            if r.failsafe
                && failsafes.is_empty()
                && !texts.iter().any(|x| x.1 == record::FAILSAFE_TEXT_ID)
            {
                // A file without fly's failsafe texts: the tick records only say when.
                failsafes.push(Event {
                    t,
                    what: format!("failsafe fired (phase {name})"),
                });
            }
            if r.source == ControlSource::Idle {
                // A ground-idle tick: no controller ran; its command enters the estimator.
                let idle = Input::new(0.0, 0.0, 0.0, fly.ground_idle_thrust_n);
                feed.est.note_command(t, &idle);
                note_sent(&mut offset_free, tk.sent);
                continue;
            }
            if let Some((x, _)) = est {
                check.ticks += 1;
                let dv = (Vector3::new(x[idx::X], x[idx::Y], x[idx::Z])
                    - Vector3::new(r.xc[idx::X], r.xc[idx::Y], r.xc[idx::Z]))
                .norm();
                check.max_vehicle_position_m = check.max_vehicle_position_m.max(dv);
                sq[0] += dv * dv;
                if !r.slack {
                    let dl = (x[idx::XL] - r.xc[idx::XL]).hypot(x[idx::YL] - r.xc[idx::YL]);
                    check.max_load_position_m = check.max_load_position_m.max(dl);
                    sq[1] += dl * dl;
                    check.taut_ticks += 1;
                }
                let dx = controller_state(x, r.slack) - r.xc;
                check.max_state_abs = check.max_state_abs.max(dx.amax());
            }
        }
        let xc = match (&tk.rec, est) {
            (Some(r), _) if !opts.reestimate => r.xc,
            (Some(r), Some((x, _))) => controller_state(x, r.slack),
            (None, Some((x, _))) => *x,
            _ => continue,
        };
        let source = tk.rec.map(|r| r.source).unwrap_or(ControlSource::Primary);
        // The state is the one predicted to when the command takes effect (fly's rule).
        let t_apply = t + cfg.estimator.command_delay;
        let integrate = tk.rec.map(|r| r.integrate).unwrap_or(true);
        let slack = tk.rec.is_some_and(|r| r.slack);
        offset_free.observe(t_apply, &xc, integrate && !slack);
        if fly.offset_free.enabled {
            of_report.take(&offset_free);
        }
        let cmd = match solved.as_ref().and_then(|c| c[i]) {
            Some(cmd) => cmd,
            None => {
                let before = PhaseReference {
                    segment: parallel::previous_segment(&ticks, i).unwrap_or(segment),
                    trajectory: trajectory.as_ref(),
                };
                let mut cmd = parallel::tick_command(
                    opts.controller.as_mut(),
                    opts.lqr.as_mut(),
                    source,
                    tk.ahead.as_ref().map(|a| (a, &before as &dyn Reference)),
                    t_apply,
                    &offset_free.controller_state(&xc),
                    &reference,
                    &limits,
                );
                cmd.u = offset_free.vehicle_input(&cmd.u);
                cmd
            }
        };
        let dt = match &tk.rec {
            Some(r) => r.dt,
            None => last_t.map(|l| (t - l).clamp(0.0, 0.1)).unwrap_or(0.0),
        };
        last_t = Some(t);
        let z_err = xc[idx::Z] - reference.position(t_apply).z;
        let u = zi.apply(&fly.z_integrator, dt, z_err, &cmd.u, &limits, integrate);
        if tk.rec.is_some_and(|r| r.fallback) {
            diff.fly_fallback_ticks += 1;
            diff.first_fly_fallback_t.get_or_insert(t);
        }
        let setpoint = to_setpoint(&u, &limits, &fly.thrust);
        let mut as_sent = false;
        if let (Ok(sp), Some(rc)) = (&setpoint, tk.sent.as_ref()) {
            let r = sp.rates();
            let d = [
                (r[0] - rc.rates[0]).abs(),
                (r[1] - rc.rates[1]).abs(),
                (r[2] - rc.rates[2]).abs(),
                (sp.thrust() - rc.thrust).abs(),
            ];
            as_sent = d.iter().all(|v| *v <= SAME_COMMAND);
            for ((m, sum), v) in diff.max_abs.iter_mut().zip(sums.iter_mut()).zip(d) {
                *m = m.max(v);
                *sum += v;
            }
            diff.compared += 1;
            if diff.first_fly_fallback_t.is_none() {
                diff.compared_before_fallback += 1;
                for (m, v) in diff.max_abs_before_fallback.iter_mut().zip(d) {
                    *m = m.max(v);
                }
            }
        } else {
            diff.unmatched += 1;
        }
        // The estimator predicts with what the vehicle was sent. Where the recomputed
        // command is the one sent (to the wire's f32 rounding) it is taken as computed:
        // bit-identical to what fly's estimator noted. Otherwise (fly's solve fell back on
        // its wall-clock limit, another controller or config is replayed, another tool's
        // file) it is the recorded command, as the wire has it: the mocap in the file
        // shows the vehicle flying that one.
        let fly_fell_back = tk.rec.is_some_and(|r| r.fallback);
        let sent = match tk.sent {
            Some(c) if fly_fell_back || !as_sent => Some(Input::new(
                c.rates[0],
                c.rates[1],
                c.rates[2],
                fly.thrust.thrust_n(c.thrust),
            )),
            _ => setpoint.is_ok().then_some(u),
        };
        if let Some(sent) = sent {
            feed.est.note_command(t, &sent);
        }
        note_sent(&mut offset_free, tk.sent);
        let x = xc;
        let fallback = cmd.fallback != Fallback::None;
        let tick = Tick {
            t,
            x,
            x_ref: reference.state(t_apply),
            z_load: model::load_position(&p, &x).z,
            swing: model::swing_angle(&p, &x),
            tension: model::tension(&p, &x, &u),
            u,
            solve_ms: tk.rec.map(|r| r.solve_ms).unwrap_or(0.0),
            iterations: cmd.iterations,
            status: cmd.status.as_str(),
            fallback,
        };
        out_ticks.push(tick);
        let tracking = match &tk.rec {
            Some(r) => r.phase == crate::fly::Phase::Track,
            None => t >= reference_t0,
        };
        if tracking {
            let t0 = *track_t0.get_or_insert(match (&tk.rec, segment) {
                (Some(_), Segment::Trajectory { t0 }) => t0,
                (Some(_), _) => t,
                (None, _) => reference_t0,
            });
            track.push(Tick { t: t - t0, ..tick });
        }
    }
    if diff.compared > 0 {
        for (m, sum) in diff.mean_abs.iter_mut().zip(sums) {
            *m = sum / diff.compared as f64;
        }
    }

    let (modes, warnings) = link_stats::modes_and_warnings(records, &order, base, gcs);
    failsafes.extend(warnings);
    for (ts, id, text) in &texts {
        if *id == record::FAILSAFE_TEXT_ID {
            failsafes.push(Event {
                t: (*ts as i128 - base) as f64 * 1e-6,
                what: text
                    .strip_prefix(record::FAILSAFE_PREFIX)
                    .map_or_else(|| text.clone(), |reason| format!("fly failsafe: {reason}")),
            });
        }
    }
    failsafes.sort_by(|a, b| a.t.total_cmp(&b.t));
    let link = link_stats::compute(records, &order, gcs, cfg.fly.mocap_system_id);
    let span = ticks.last().map(|k| k.t).unwrap_or(0.0) - ticks.first().map(|k| k.t).unwrap_or(0.0);
    let tname = trajectory.name();
    let info = RunInfo {
        controller: opts.controller.name(),
        solver: opts.controller.solver_name(),
        trajectory: &tname,
        tick_s,
        wall_s: (span * 1e6).round() / 1e6,
    };
    let metrics = metrics::compute(&track, &limits, &info);
    check.rms_vehicle_position_m = (sq[0] / check.ticks.max(1) as f64).sqrt();
    check.rms_load_position_m = (sq[1] / check.taut_ticks.max(1) as f64).sqrt();
    check.stats = feed.est.stats();
    ReplayResult {
        metrics,
        reference: reference_desc,
        state_source,
        commands: diff,
        phases,
        modes,
        failsafes,
        estimator: check,
        link,
        ticks: out_ticks,
        track,
        counts,
        rejected_stamps,
        rejected_tick_records,
        latency: crate::metrics::Latency::of(
            &records
                .iter()
                .filter(|r| r.header.system_id as u8 == gcs)
                .filter_map(|r| match &r.msg {
                    // Left the socket at the record's time (fly writes it then).
                    MavMessage::DEBUG_VECT(d) => {
                        crate::fly::record::latency_from_message(d).map(|(a, s)| (rel(r), a, s))
                    }
                    _ => None,
                })
                .collect::<Vec<_>>(),
        ),
        tick_records: ticks_in
            .iter()
            .filter(|(r, _, _)| r.source != ControlSource::Idle)
            .count(),
        ahead_ticks: (
            ticks_in.iter().filter(|k| k.2.is_some()).count(),
            ticks_in
                .iter()
                .filter(|k| k.2.is_some_and(|a| a.used))
                .count(),
        ),
        offset_free: fly.offset_free.enabled.then_some(of_report),
    }
}

/// fly's recorded texts (STATUSTEXT from the ground station's system id, reassembled):
/// (tlog timestamp µs, STATUSTEXT id, text), in file order.
fn fly_texts(records: &[TlogRecord], gcs: u8) -> Vec<(u64, u16, String)> {
    let mut asm = record::TextAssembler::default();
    let mut out = Vec::new();
    for r in records {
        if let MavMessage::STATUSTEXT(d) = &r.msg {
            if r.header.system_id as u8 == gcs {
                if let Some((id, text)) = asm.push(d) {
                    out.push((r.timestamp_us, id, text));
                }
            }
        }
    }
    out
}

/// At most 80 characters of `s`, for messages.
fn short(s: &str) -> String {
    match s.char_indices().nth(80) {
        Some((i, _)) => format!("{}…", &s[..i]),
        None => s.to_string(),
    }
}

/// Candidate starts of the best fit's coarse pass, at the most [-] (10 minutes of its
/// 0.05 s grid).
const BEST_FIT_CANDIDATES: usize = 12_000;
/// Points the best fit compares, at the most [-].
const BEST_FIT_POINTS: usize = 2000;

/// The start t0 [s] of the trajectory that minimises the mean squared horizontal distance
/// between the estimated vehicle positions and the trajectory at t − t0.
///
/// Coarse to fine, bounded by the number of points whatever their times: a grid of 0.05 s
/// over the points' span where that is at most [`BEST_FIT_CANDIDATES`] starts (flights of
/// up to 10 minutes), else that many starts taken among the points' own times; then
/// refined around the best to 1 ms.
fn best_fit(pts: &[(f64, Vector3<f64>)], trajectory: &dyn Reference) -> f64 {
    let (Some(first), Some(last)) = (pts.first(), pts.last()) else {
        return 0.0;
    };
    let stride = (pts.len() / BEST_FIT_POINTS).max(1);
    let cost = |t0: f64| -> f64 {
        let mut s = 0.0;
        let mut n = 0.0f64;
        for (t, p) in pts.iter().step_by(stride) {
            let r = trajectory.position((t - t0).max(0.0));
            s += (p - Vector3::new(r.x, r.y, 0.0)).norm_squared();
            n += 1.0;
        }
        s / n.max(1.0)
    };
    let mut best = (first.0, f64::INFINITY);
    let consider = |t0: f64, best: &mut (f64, f64)| {
        let c = cost(t0);
        if c < best.1 {
            *best = (t0, c);
        }
    };
    let span = last.0 - first.0;
    if span.is_finite() && span / 0.05 <= BEST_FIT_CANDIDATES as f64 {
        // The grid, its count bounded also where 0.05 s is below the times' resolution.
        let mut t0 = first.0;
        for _ in 0..BEST_FIT_CANDIDATES + 2 {
            if t0 > last.0 {
                break;
            }
            consider(t0, &mut best);
            t0 += 0.05;
        }
        let centre = best.0;
        let mut lo = centre - 0.05;
        for _ in 0..=101 {
            if lo > centre + 0.05 {
                break;
            }
            consider(lo, &mut best);
            lo += 0.001;
        }
    } else {
        let step = (pts.len() / BEST_FIT_CANDIDATES).max(1);
        for (t, _) in pts.iter().step_by(step) {
            consider(*t, &mut best);
        }
        // Refine by tenths of the candidates' mean spacing, down to 1 ms: at most
        // log10(span / 1 ms) levels (17 for a century) of 21 starts each.
        let mut h = span / (pts.len() / step).max(1) as f64;
        while h.is_finite() && h > 1e-3 {
            let centre = best.0;
            for k in -10..=10 {
                consider(centre + k as f64 * h / 10.0, &mut best);
            }
            h /= 10.0;
        }
    }
    (best.0 * 1e3).round() / 1e3
}

/// Write `trajectory.csv` (every replayed tick) and the figures (ground track and x(t) of
/// the tracking phase, swing angle and solve time over the flight) into `dir` (created).
pub fn write_outputs(
    r: &ReplayResult,
    dir: &std::path::Path,
    title: &str,
) -> Result<Vec<std::path::PathBuf>, String> {
    use crate::plots::{self, Series};
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let mut files = Vec::new();
    let csv = dir.join("trajectory.csv");
    crate::sim::output::write_csv(&csv, &r.ticks).map_err(|e| format!("{}: {e}", csv.display()))?;
    files.push(csv);
    let figures = if r.track.is_empty() {
        &r.ticks
    } else {
        &r.track
    };
    let e = |e: plots::PlotError| e.to_string();
    files.extend(plots::ground_track(dir, figures, title).map_err(e)?);
    files.extend(plots::x_of_t(dir, figures, title).map_err(e)?);
    let swing = [Series {
        label: "swing angle".into(),
        color: plots::LOAD_COLOR,
        points: r
            .ticks
            .iter()
            .map(|k| (k.t, k.swing.to_degrees()))
            .collect(),
    }];
    files.extend(
        plots::line_plot(
            &dir.join("swing"),
            &format!("swing angle: {title}"),
            "t [s]",
            "swing [deg]",
            &swing,
            false,
        )
        .map_err(e)?,
    );
    let solve = [Series {
        label: "solve time (recorded)".into(),
        color: plots::VEHICLE_COLOR,
        points: r.ticks.iter().map(|k| (k.t, k.solve_ms)).collect(),
    }];
    files.extend(
        plots::line_plot(
            &dir.join("solve_time"),
            &format!("solve time: {title}"),
            "t [s]",
            "solve [ms]",
            &solve,
            false,
        )
        .map_err(e)?,
    );
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mpc::FigureEight;

    /// The figure-eight flown from t0 = 3 s, sampled at 20 Hz for 20 s, plus `extra`.
    fn flown(extra: &[(f64, Vector3<f64>)]) -> Vec<(f64, Vector3<f64>)> {
        let f = FigureEight::default();
        let mut pts: Vec<_> = (0..400)
            .map(|k| {
                let t = 3.0 + k as f64 * 0.05;
                let r = f.position(t - 3.0);
                (t, Vector3::new(r.x, r.y, 0.0))
            })
            .collect();
        pts.extend_from_slice(extra);
        pts
    }

    #[test]
    fn best_fit_finds_the_start_and_is_bounded_whatever_the_times() {
        let f = FigureEight::default();
        assert_eq!(best_fit(&flown(&[]), &f), 3.0);
        // One point a century later (the times' resolution there is far coarser than the
        // grid's 0.05 s step): the coarse pass takes the points' own times, the refinement
        // at most 17 levels; the start is still found.
        let far = flown(&[(3.2e9, Vector3::zeros())]);
        let t0 = best_fit(&far, &f);
        assert!((t0 - 3.0).abs() < 0.01, "{t0}");
        // Absurd times: an answer, not a hang.
        let absurd = flown(&[(1e300, Vector3::zeros())]);
        assert!(best_fit(&absurd, &f).is_finite());
    }
}
